"""The simulated ESC gateway: the sketch's logic in Python on a pty (:mod:`.emulator`), the real sketch on a
simulated ATmega2560 (:mod:`.mcu`), and the plant driven by the pulses either sends (:mod:`.plant`)."""
