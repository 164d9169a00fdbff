"""MAVLink: the only package that knows it (the endpoint, the flight log's format)."""
