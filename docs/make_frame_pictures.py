"""Draw docs/img/frames/*.svg, one picture per frame and motor numbering, from the one motor table.

Run from the repository's root: ``python docs/make_frame_pictures.py``.  Motor positions, spins and
test letters come from :func:`fcd.models.motors.motor_table`, the gateway pin of each output from
the firmware's pin table (firmware/arduino/README.md, "Pins and timers"), so a picture cannot say
what the code does not; tests/test_frame_pictures.py checks the committed files equal a fresh render.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from fcd.models.motors import MOTOR_ORDERS, motor_table

ROOT = Path(__file__).resolve().parent.parent
OUT_DIR = ROOT / "docs" / "img" / "frames"
PIN_TABLE = ROOT / "firmware" / "arduino" / "README.md"
SIZE, CENTRE, ARM, PROP = 420, 210, 120, 46
MIDDLE_Y = CENTRE + 50  # the body's centre on the page, below the title and the nose
COLOURS = {"CW": "#1f6fb4", "CCW": "#2e9a3e"}


def gateway_pins(readme: Path = PIN_TABLE) -> dict[int, str]:
    """Output number -> the Mega's pin, from the firmware README's "| M1 | D6 | PH3 | ... |" rows."""
    pins = {int(n): pin for n, pin in re.findall(r"^\| M(\d) \| (D\d+) \|", readme.read_text(), re.MULTILINE)}
    if sorted(pins) != [1, 2, 3, 4]:
        raise ValueError(f"{readme}: no pin table for M1..M4")
    return pins


def _spin_arrow(x: float, y: float, spin: str) -> str:
    """An arc over the propeller's top, its head the way the propeller turns (screen y points down)."""
    r = PROP - 8
    # SVG's sweep flag 1 turns clockwise on the screen: left, over the top, to the right.
    start, end, sweep = ((x - r, y), (x + r, y), 1) if spin == "CW" else ((x + r, y), (x - r, y), 0)
    return (f'<path d="M {start[0]:.1f} {start[1]:.1f} A {r} {r} 0 0 {sweep} {end[0]:.1f} {end[1]:.1f}" '
            f'fill="none" stroke="{COLOURS[spin]}" stroke-width="3" marker-end="url(#head-{spin})"/>')


def render(frame: str, order: str) -> str:
    """The SVG text of ``frame`` ('X' or '+') in ``order``'s numbering."""
    pins = gateway_pins()
    reach = ARM if frame == "+" else ARM * 0.7071
    title = f"Quad {frame}, {'ArduCopter' if order == 'ardupilot' else 'the thesis'}'s numbering"
    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{SIZE}" height="{SIZE + 100}" '
        f'viewBox="0 0 {SIZE} {SIZE + 100}" font-family="sans-serif">',
        f"<title>{title}</title>",
        "<defs>" + "".join(
            f'<marker id="head-{spin}" markerUnits="userSpaceOnUse" markerWidth="12" markerHeight="12" '
            f'refX="6" refY="6" orient="auto"><path d="M0,0 L12,6 L0,12 z" fill="{colour}"/></marker>' for spin, colour in COLOURS.items()) + "</defs>",
        f'<rect width="{SIZE}" height="{SIZE + 100}" fill="white"/>',
        f'<text x="{CENTRE}" y="22" text-anchor="middle" font-size="15" font-weight="bold">{title}</text>',
        f'<path d="M {CENTRE} 44 l -12 20 h 24 z" fill="#444"/>',
        f'<text x="{CENTRE}" y="78" text-anchor="middle" font-size="11" fill="#444">FRONT</text>',
    ]
    for m in motor_table(frame, order):
        x, y = CENTRE - m.left * reach, MIDDLE_Y - m.forward * reach
        parts.append(f'<line x1="{CENTRE}" y1="{MIDDLE_Y}" x2="{x:.1f}" y2="{y:.1f}" stroke="#888" '
                     'stroke-width="8" stroke-linecap="round"/>')
    parts.append(f'<rect x="{CENTRE - 22}" y="{MIDDLE_Y - 22}" width="44" height="44" rx="6" fill="#666"/>')
    for m in motor_table(frame, order):
        x, y = CENTRE - m.left * reach, MIDDLE_Y - m.forward * reach
        parts += [
            f'<circle cx="{x:.1f}" cy="{y:.1f}" r="{PROP}" fill="#f4f4f4" stroke="{COLOURS[m.spin]}" stroke-width="2"/>',
            _spin_arrow(x, y, m.spin),
            f'<text x="{x:.1f}" y="{y + 2:.1f}" text-anchor="middle" font-size="20" font-weight="bold">M{m.number}</text>',
            f'<text x="{x:.1f}" y="{y + 20:.1f}" text-anchor="middle" font-size="12">{m.test_letter} · {m.spin}'
            f" · {pins[m.number]}</text>",
        ]
    parts += [
        f'<text x="{CENTRE}" y="{SIZE + 68}" text-anchor="middle" font-size="11" fill="#444">'
        "Seen from above. Mn: gateway output n (SERVO_OUTPUT_RAW servo n).</text>",
        f'<text x="{CENTRE}" y="{SIZE + 84}" text-anchor="middle" font-size="11" fill="#444">'
        "Letter: motor-test order. CW / CCW: propeller. D#: the Mega's pin.</text>",
        "</svg>", ""]
    return "\n".join(parts)


def pictures() -> dict[Path, str]:
    """Every picture's path and text."""
    return {OUT_DIR / f"quad-{'x' if frame == 'X' else 'plus'}-{order}.svg": render(frame, order)
            for order in MOTOR_ORDERS for frame in ("X", "+")}


def main() -> int:
    """Write the pictures; exit 0."""
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    for path, text in pictures().items():
        path.write_text(text, encoding="utf-8")
        print(f"wrote {path.relative_to(ROOT)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
