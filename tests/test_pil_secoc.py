"""The bus authentication on the emulated Cortex-M4 (firmware/port/cortex-m4/secoc_cost.c in QEMU,
issue 23): the image built with the port's flags runs the node layer's AES-CMAC, every MAC it makes
verifies there (it exits non-zero otherwise), and it reports the key set-up and a MAC and a check
at each frame length. The figures themselves are `make bench`'s (out/bench/secoc.json)."""
from __future__ import annotations

import pytest

from host.pil import secoc_cost

pytestmark = pytest.mark.pil


def test_the_cortex_m4_image_makes_and_verifies_a_mac_at_every_frame_length():
    fig = secoc_cost.measure()
    lengths = [2, 8, 12, 24, 48, 64]
    assert sorted(fig["mac"]) == lengths and sorted(fig["verify"]) == lengths
    assert fig["cmac_init"] > 0 and all(v > 0 for v in (*fig["mac"].values(), *fig["verify"].values()))
    # a MAC's work is its AES blocks: payloads with the same number of blocks cost the same within
    # 2 % (the copy of the payload is the only per-byte work), a check is a MAC and a compare
    blocks = secoc_cost.report(fig)["aes_blocks_by_payload_bytes"]
    for a in lengths:
        assert fig["mac"][a] < fig["verify"][a] <= fig["mac"][a] + 100, (a, fig)
        for b in lengths:
            if blocks[a] == blocks[b]:
                assert abs(fig["verify"][a] - fig["verify"][b]) <= 0.02 * fig["verify"][a], (a, b, fig)
