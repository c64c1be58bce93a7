"""Fault injectors: between the bus master's frames of a period and the wire (BusMaster's
`injector`), they drop, hold back, duplicate or corrupt frames, and record what they did."""
from __future__ import annotations

import random
from typing import Sequence

Frame = tuple[str, "int | None", int, bytes]     # (stream, node, can_id, data)


class Injector:
    """Passes every frame; subclasses change what goes out. `events` records each action:
    {"k", "stream", "node", "action"}."""

    kind = "none"

    def __init__(self) -> None:
        self.events: list[dict] = []
        self.dropped = 0

    def describe(self) -> dict:
        return {"kind": self.kind}

    def _note(self, k: int, f: Frame, action: str) -> None:
        self.events.append({"k": k, "stream": f[0], "node": f[1], "action": action})

    def period(self, k: int, frames: list[Frame]) -> list[tuple[int, bytes]]:
        return [(cid, d) for _, _, cid, d in frames]

    def _act(self, cid: int, d: bytes, out: list, after_sync: list, held: list, copies: int,
             rng: random.Random) -> None:
        """What self.kind does to one hit frame: drop it, flip one bit, send it `copies` times,
        send it after the period's SYNC (late), or hold it for the next period (reorder)."""
        if self.kind == "drop":
            self.dropped += 1
        elif self.kind == "corrupt":
            out.append((cid, _flip_bit(d, rng)))
        elif self.kind == "dup":
            out.extend([(cid, d)] * copies)
        elif self.kind == "late":
            after_sync.append((cid, d))
        elif self.kind == "reorder":
            held.append((cid, d))


def _flip_bit(data: bytes, rng: random.Random) -> bytes:
    b = bytearray(data)
    i = rng.randrange(len(b) * 8)
    b[i // 8] ^= 1 << (i % 8)
    return bytes(b)


class Targeted(Injector):
    """`action` on the frames of (stream, node) in the periods `ks`: drop, corrupt (one bit
    flipped), dup (sent `copies` times), late (after the period's SYNC), reorder (after the same
    stream's frame of the next period, i.e. stale by then)."""

    def __init__(self, action: str, stream: str, node: int | None, ks: Sequence[int], copies: int = 3,
                 seed: int = 5) -> None:
        super().__init__()
        self.kind, self.stream, self.node, self.ks, self.copies = action, stream, node, set(ks), copies
        self.rng = random.Random(seed)
        self._held: list[tuple[int, bytes]] = []

    def describe(self) -> dict:
        d = {"kind": self.kind, "stream": self.stream, "node": self.node, "periods": sorted(self.ks)}
        if self.kind == "dup":
            d["copies"] = self.copies
        return d

    def period(self, k, frames):
        out, after_sync, held_next = [], [], []
        for f in frames:
            s, n, cid, d = f
            if (s, n) != (self.stream, self.node) or k not in self.ks:
                out.append((cid, d))
                if (s, n) == (self.stream, self.node) and self._held:
                    out.extend(self._held)            # the held frame after its successor: stale
                    self._held = []
                continue
            self._note(k, f, self.kind)
            self._act(cid, d, out, after_sync, held_next, self.copies, self.rng)
        self._held.extend(held_next)
        return out + after_sync


class Random(Injector):
    """`action` on a share `rate` of the cyclic frames of every stream (seeded), isolated: a
    frame is never hit when its stream's previous frame was (so every loss is a single loss and
    has to be bridged). Actions: drop, corrupt, dup, late (after the period's SYNC; SYNC frames
    themselves are not held back)."""

    def __init__(self, action: str, rate: float, seed: int = 1) -> None:
        super().__init__()
        self.kind, self.rate = action, rate
        self.rng = random.Random(seed)
        self._last: dict[tuple, int] = {}

    def describe(self) -> dict:
        streams = sorted({e["stream"] for e in self.events})
        return {"kind": self.kind, "rate": self.rate,
                "streams": "every cyclic stream of the master (and the plant's ENCODER on the bus), all nodes",
                "isolated": True, "count": len(self.events),
                "by_stream": {s: sum(1 for e in self.events if e["stream"] == s) for s in streams}}

    def period(self, k, frames):
        out, after_sync = [], []
        for f in frames:
            s, n, cid, d = f
            key = (s, n)
            hit = (self.rng.random() < self.rate and self._last.get(key, -10) < k - 1
                   and not (self.kind == "late" and s == "SYNC"))
            if not hit:
                out.append((cid, d))
                continue
            self._last[key] = k
            self._note(k, f, self.kind)
            self._act(cid, d, out, after_sync, [], 2, self.rng)
        return out + after_sync


class StopStreams(Injector):
    """From period `k0` on, no frame of `streams` goes out (the SYNC stopping, or the plant)."""

    def __init__(self, k0: int, streams: Sequence[str]) -> None:
        super().__init__()
        self.kind, self.k0, self.streams = "stop", k0, tuple(streams)

    def describe(self) -> dict:
        return {"kind": "stop", "from_period": self.k0, "streams": list(self.streams), "count": self.dropped}

    def period(self, k, frames):
        out = []
        for f in frames:
            if k >= self.k0 and f[0] in self.streams:
                self.dropped += 1
                if k == self.k0:
                    self._note(k, f, "stop")
                continue
            out.append((f[2], f[3]))
        return out
