"""The sketch's C codec and state machine on the host: the shared vectors and a fuzz, sanitized."""

import re
import subprocess

import pytest

from sitl.gateway.mcu import build_firmware

pytestmark = pytest.mark.e2e


def test_the_c_codec_passes_every_vector_and_the_fuzz_under_asan_and_ubsan():
    build = build_firmware()  # -Wall -Wextra -Werror -fsanitize=address,undefined
    result = subprocess.run([str(build.host_tests), "2000000"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "runtime error" not in result.stderr and "AddressSanitizer" not in result.stderr
    counts = re.search(r"^(\d+) passed, (\d+) failed$", result.stdout, re.MULTILINE)
    assert counts and int(counts[1]) > 100 and counts[2] == "0", result.stdout
    fuzz = re.search(r"fuzz: (\d+) bytes, (\d+) frames planted and recovered", result.stdout)
    assert fuzz and int(fuzz[1]) >= 2_000_000 and int(fuzz[2]) > 10_000, result.stdout
