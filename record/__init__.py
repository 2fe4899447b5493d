"""Recording, replay and live views of a running gmpcc (issue 14): MCAP files of what went over
Zenoh, Foxglove scene and timing views built from the messages, replay with shifted stamps.
Between orchestration/ and cli/ in the layer order; zenoh only through common.runtime."""
