"""The terminal map: local metres around home and a Braille-dot canvas, with no map tiles."""
