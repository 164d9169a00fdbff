"""Pilot input: keyboard sticks and a game controller, both ending in MANUAL_CONTROL."""
