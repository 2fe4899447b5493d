"""The live viewer's sink: the views of `record.scene` (the scene, timing per service) on a
Foxglove WebSocket server (the Foxglove SDK, the `view` extra), channels advertised as their
first message comes. Raw payloads and liveliness are not served (Foxglove cannot read msgpack)."""
from __future__ import annotations


class FoxgloveSink:
    def __init__(self, port: int = 8765, host: str = "127.0.0.1"):
        try:
            import foxglove
        except ImportError:
            raise RuntimeError("the live viewer needs the Foxglove SDK: "
                               "pip install 'gmpcc[view]'") from None
        self._fg = foxglove
        self._server = foxglove.start_server(host=host, port=port, name="gmpcc")
        self.port = self._server.port
        self._channels: dict = {}
        self.messages = 0

    def raw(self, full_key, payload, t_s, msg_type) -> None:
        pass

    def alive(self, full_key, alive, t_s) -> None:
        pass

    def view(self, topic: str, schema: str, json_schema: bytes, doc: dict, t_s: float) -> None:
        ch = self._channels.get(topic)
        if ch is None:
            ch = self._channels[topic] = self._fg.Channel(
                topic, message_encoding="json",
                schema=self._fg.Schema(name=schema, encoding="jsonschema", data=json_schema))
        ch.log(doc, log_time=int(round(t_s * 1e9)))
        self.messages += 1

    def close(self) -> None:
        if self._server is not None:
            for ch in self._channels.values():
                ch.close()
            self._server.stop()
            self._server = None
