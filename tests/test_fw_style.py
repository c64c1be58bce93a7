"""C style of firmware/ that the compiler does not enforce: braces around the body of every if,
for, while and else (MISRA C:2012 rule 15.6), in code (clang-tidy
readability-braces-around-statements as an error) and in macro bodies
(firmware/tools/check_macro_braces.py), over core/ node/ port/ fuzz/ bench/ and the headers."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

FW = Path(__file__).resolve().parents[1] / "firmware"
sys.path.insert(0, str(FW / "tools"))
import check_macro_braces  # noqa: E402


@pytest.mark.skipif(shutil.which("clang-tidy") is None, reason="clang-tidy not installed (host/scripts/setup.sh)")
def test_every_statement_body_in_firmware_has_braces():
    r = subprocess.run(["make", "-s", "-C", str(FW), "check-style"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, (r.stdout + r.stderr)[-4000:]


@pytest.mark.parametrize("body,bad", [
    ("#define A(x) do { if (x) { return 1; } } while (0)", []),
    ("#define B(x) do { if (x) return 1; } while (0)", ["if"]),
    ("#define C(n) for (int i = 0; i < (n); i++) f(i)", ["for"]),
    ("#define D(x) if ((x) > (g(1))) { a(); } else b()", ["else"]),
    ("#define E(x) if (x) { a(); } else if (y) { b(); }", []),
])
def test_the_macro_check_finds_unbraced_bodies_and_only_those(body, bad):
    (_, text), = check_macro_braces.defines(body)
    assert list(check_macro_braces.offences(text)) == bad
