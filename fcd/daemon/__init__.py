"""The daemon: the flight core (pure, one call per control period) and its thin runtime shell."""
