"""Closed-loop scenarios: the loop itself (:mod:`.closed_loop`), the scenarios (:mod:`.library`), how they
are flown and judged (:mod:`.flights`), the simulated pilot (:mod:`.pilot`) and the thesis comparison
(:mod:`.comparison`)."""
