"""``fcd bench ipc``: a period's output handed to another process, by each mechanism, arrives whole."""

import numpy as np
import pytest

from bench.ipc import MECHANISMS, RECORD_FLOATS, ipc, pack_record, sample_output

pytestmark = pytest.mark.scenario  # a second of a SITL core, for a real output


def test_a_record_holds_the_output_s_numbers_in_their_places():
    out = sample_output()
    record = np.frombuffer(pack_record(out, np.empty(RECORD_FLOATS), 12.5), dtype=np.float64)
    assert record[0] == 12.5 and record[1:4].tolist() == [out.armed, out.saturated, out.landed]
    np.testing.assert_array_equal(record[4:8], out.motor_commands)
    np.testing.assert_array_equal(record[8:20], out.estimate)
    np.testing.assert_array_equal(record[20:32], out.reference)
    np.testing.assert_array_equal(record[32:36], out.u)


@pytest.mark.e2e  # a second, real process
def test_every_mechanism_delivers_every_period_it_did_not_drop():
    figures = ipc(seconds=0.25)
    assert figures["periods"] == 100
    for mechanism in MECHANISMS:
        assert figures[f"{mechanism}_lost"] == 0
        assert figures[f"{mechanism}_latency_us_p50"] > 0.0
