"""docs/img/frames/*.svg are what docs/make_frame_pictures.py draws from the motor table, and the
gateway pin of each output is the same in the firmware's README, its sketch and its simulator."""

import importlib.util
import re
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("make_frame_pictures", ROOT / "docs" / "make_frame_pictures.py")
pictures = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(pictures)


def test_the_committed_pictures_equal_a_fresh_render():
    rendered = pictures.pictures()
    assert len(rendered) == 4
    for path, text in rendered.items():
        assert path.read_text(encoding="utf-8") == text, f"{path.name}: run python docs/make_frame_pictures.py"
    x = rendered[pictures.OUT_DIR / "quad-x-ardupilot.svg"]
    assert "M1</text>" in x and "A · CCW · D6" in x  # ArduCopter's M1, front-right, test A, on D6


def test_every_statement_of_the_gateway_pins_agrees():
    pins = pictures.gateway_pins()
    assert pins == {1: "D6", 2: "D7", 3: "D8", 4: "D5"}
    sketch = (ROOT / "firmware/arduino/esc_gateway/esc_gateway.ino").read_text()
    simulator = (ROOT / "firmware/arduino/sim/gwsim.c").read_text()
    assert dict((int(n), p) for n, p in re.findall(r"M(\d) (D\d+) ", sketch)) == pins
    assert dict((int(n), p) for n, p in re.findall(r'"M(\d) (D\d+)"', simulator)) == pins
