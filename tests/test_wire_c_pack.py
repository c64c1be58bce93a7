"""The C pack/unpack that cantools generates from the DBC (firmware/build/gen/fj_can.c, compiled with
-Wall -Wextra -Wconversion -Werror) produces byte for byte what cantools' Python encoding does,
for every message, and unpacks those bytes to the same raw values."""
from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path

import pytest
from hypothesis import given, settings, strategies as st

from host.canbus import wire

REPO = Path(__file__).resolve().parent.parent
BIN = REPO / "firmware" / "build" / "linux" / "wire_vectors"

pytestmark = pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                                reason="needs make and a C compiler")


class CHarness:
    def __init__(self) -> None:
        self.p = subprocess.Popen([str(BIN)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)

    def ask(self, line: str) -> str:
        assert self.p.stdin and self.p.stdout
        self.p.stdin.write(line + "\n")
        self.p.stdin.flush()
        return self.p.stdout.readline().strip()

    def close(self) -> None:
        if self.p.stdin:
            self.p.stdin.close()
        self.p.wait(5)


@pytest.fixture(scope="module")
def c():
    subprocess.run(["make", "-s", "-C", str(REPO / "firmware" / "port" / "linux"), str(BIN)], check=True)
    h = CHarness()
    yield h
    h.close()


def raw_strategy(message):
    sigs = []
    for s in message.signals:
        if s.is_signed:
            lo, hi = -(1 << (s.length - 1)), (1 << (s.length - 1)) - 1
        else:
            lo, hi = 0, (1 << s.length) - 1
        # the DBC range where it is narrower (cantools' strict encode enforces it)
        if s.minimum is not None:
            lo = max(lo, math.ceil(s.minimum / s.scale) if s.scale != 1 else int(s.minimum))
        if s.maximum is not None:
            hi = min(hi, math.floor(s.maximum / s.scale) if s.scale != 1 else int(s.maximum))
        sigs.append(st.tuples(st.just(s.name), st.integers(lo, hi)))
    return st.tuples(*sigs).map(dict)


MESSAGES = [m.name for m in wire.database().messages]


@pytest.mark.parametrize("name", MESSAGES)
def test_c_pack_equals_cantools_encode_and_c_unpack_inverts_it(c, name):
    m = wire.database().get_message_by_name(name)

    @settings(max_examples=150, deadline=None)
    @given(raw=raw_strategy(m))
    def check(raw):
        py = wire.encode_raw(name, raw)
        reply = c.ask("pack " + name + " " + " ".join(str(raw[s.name]) for s in m.signals))
        assert reply == "ok " + py.hex().upper()
        back = c.ask(f"unpack {name} {py.hex()}")
        assert back == "ok " + " ".join(str(raw[s.name]) for s in m.signals)
        assert wire.decode_raw(name, py) == raw

    check()


def test_c_unpack_rejects_a_short_frame(c):
    # the generated unpack reports a wrong size as an error value, it does not read past the end
    assert c.ask("unpack TORQUE 00").startswith("err")


def test_c_pack_of_a_full_frame_matches_the_typed_python_encoding(c):
    # the typed layer (scaled values, CRC computed) over the same bytes as the raw C pack
    f = wire.encode(wire.Setpoint(1.0, 0.5, -1.0, wire.Mode.PD_VS, 0xBEEF, 14), 3)
    raw = wire.decode_raw("SETPOINT", f.data)
    m = wire.database().get_message_by_name("SETPOINT")
    reply = c.ask("pack SETPOINT " + " ".join(str(raw[s.name]) for s in m.signals))
    assert reply == "ok " + f.data.hex().upper()
