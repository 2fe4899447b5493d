"""The predictor service: Kalman tracks of pedestrians from peds/detections, constant-velocity
predictions on peds/predictions.

Each tick at `rate_hz` (default 20 Hz), at time t = ctx.now_s: every detection message received
since the last tick (a QUEUE input, none lost to a faster detector) is incorporated in stamp
order, each at its own stamp; tracks undetected for track_timeout_s are deleted; the predictions
are made from the filters' latest state predicted to t, over horizon_steps steps of dt_s.

Predictions are published only while the detector feed is live: at least one detections message
has been processed and the newest arrived (runner's clock) less than `detections_timeout_s`
before t. Otherwise nothing is published, because an empty prediction would claim "no
pedestrians" when nothing is known: before the first detections (a predictor started or
restarted before its detector) and after the detector, its link or an injector stopped. The
planners then see their last predictions age and treat the pedestrians as unknown. Tracks are
still deleted after track_timeout_s while the feed is down (`diagnostics_extra`: feed_live).
"""
from __future__ import annotations

from common import keys
from common.config import WorldConfig
from common.messages import PedestrianDetections, PedestrianPredictions
from common.runtime.node import QUEUE, Input, Node, Output, TickContext
from services.predictor.config import PredictorConfig, load_config
from services.predictor.core import Predictor


class PredictorNode(Node):
    name = "predictor"
    inputs = (Input("detections", keys.PEDS_DETECTIONS, PedestrianDetections, QUEUE),)
    outputs = (Output("predictions", keys.PEDS_PREDICTIONS, PedestrianPredictions),)

    def __init__(self, config: PredictorConfig, world: WorldConfig):
        self.config = config
        self.rate_hz = config.rate_hz
        self.tick_on = None if config.tick_on == "schedule" else config.tick_on
        self.core = Predictor(config, radius_m=world.pedestrian_radius_m)
        self.messages = 0
        self.feed_live = False
        self.withheld = 0          # ticks without publication: no live detector feed

    def tick(self, ctx: TickContext) -> None:
        batch = ctx.drain("detections")
        predictions = self.core.step(batch, ctx.now_s)   # the track timeout runs on without a feed
        self.messages += len(batch)
        received_s = ctx.received_s("detections")
        self.feed_live = (self.messages > 0 and received_s is not None
                          and ctx.now_s - received_s < self.config.detections_timeout_s)
        if self.feed_live:
            ctx.publish("predictions", predictions)
        else:
            self.withheld += 1

    def diagnostics_extra(self) -> dict:
        return {**self.core.stats(), "messages": self.messages, "feed_live": self.feed_live,
                "withheld": self.withheld}


def build_node(config_path: str | None = None, world: WorldConfig | None = None,
               **overrides) -> PredictorNode:
    """The predictor from its config file (default: the package's config.yaml) with `overrides`
    of top-level fields, e.g. track_timeout_s=2.0."""
    return PredictorNode(load_config(config_path, **overrides), world or WorldConfig())
