"""Waypoint missions: the items, their validation, and the executor Auto flies."""
