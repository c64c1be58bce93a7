"""Joint drivers without processes or sockets: the firmware's own node layer (firmware/node, the
code joint_fw runs) through cffi, on a MemoryBus. The rig's protocol (host/hil/session.py) then
runs against the real C state machine, parameter server, E2E receivers and control step, and a
test needs no CAN bus, no UML and no joint_fw process.

    bus = MemoryBus()
    for n in (1, 2):
        bus.attach(VirtualDriver(n))          # out of the box: configured entirely over CAN
    session = RigSession(setup, bus.endpoint, (1, 2))

What the Linux port does around the node layer, this does too, in the same order: every received
frame to jfw_node_rx, then jfw_node_process (the SYNC watchdog, HEARTBEAT, TELEMETRY), the outbox
sent in order. Its parameter storage (the node's jfw_node_storage_t, as the port's is its
parameter file) is the stored block in memory: PARAM STORE copies the held block into it and NMT
RESET_NODE boots it again. Lockstep only: a paced driver runs on its own clock, which a MemoryBus
has not.
"""
from __future__ import annotations

import secrets
import time
from typing import Callable, Mapping

from host.canbus.auth import Keyring
from host.control import fw
from host.control.params import JointControlParams
from host.errors import ConfigError

Frame = tuple[int, bytes, bool]


def monotonic_us() -> int:
    return time.monotonic_ns() // 1000


class VirtualDriver:
    """One joint driver: the node layer of node `node_id`, booted with `params` (+ `limits`, units
    as the field names say) as its stored block, or with the core's defaults only (the control
    parameters 0: START is refused until the host wrote them) when `params` is None. `grouped`:
    layout 2 of the cyclic wire (its group's CYCLE, TORQUE_SLIM, TELEMETRY_STEP: firmware/dbc/README.md);
    `telemetry_period_us`: the TELEMETRY period of its clock (0: the node's default, 100 ms)."""

    def __init__(self, node_id: int, params: JointControlParams | None = None,
                 limits: Mapping[str, float] | None = None, clock_us: Callable[[], int] = monotonic_us,
                 lib_path=None, grouped: bool = False, telemetry_period_us: int = 0, storage: bool = True,
                 board=None, keys: Keyring | None = None, session_seed: int | None = None) -> None:
        self.ffi, self.lib = fw.load_library(lib_path)
        ffi, lib = self.ffi, self.lib
        self.node_id, self.clock_us = node_id, clock_us
        self.node = ffi.new("jfw_node_t *")
        # storage=False: none in the configuration, STORE and RESET_NODE stay pending for the
        # caller to see (the PIL's recorder refuses them: the image has no storage)
        self._storage = fw.node_storage(ffi, lib, self._store_block, self._load_block) if storage else None
        # board: the drive's encoder and power stage on the plant I/O link (host/hil/io_link.py);
        # None: the encoder comes over the control bus
        self._board = fw.node_board(ffi, board.encoder_read, board.torque_write) if board is not None else None
        # keys: the node authenticates with its keys of the keyring (layout 2), its first session
        # session_seed (random unless given, as the Linux port's getrandom); None: without
        self._keys = ffi.NULL if keys is None else ffi.new("jfw_node_keys_t *", {
            "drive_key": list(keys.drive_keys[node_id]), "cycle_key": list(keys.cycle_key)})
        cfg = ffi.new("jfw_node_config_t *", {"node_id": node_id, "paced": 0, "period_us": 0,
                                               "grouped": 1 if grouped else 0,
                                               "telemetry_period_us": telemetry_period_us,
                                               "storage": self._storage.struct if storage else ffi.NULL,
                                               "board": self._board.struct if board is not None else ffi.NULL,
                                               "keys": self._keys,
                                               "session_seed": secrets.randbits(32) if session_seed is None
                                               else session_seed})
        err = lib.jfw_node_init(self.node, cfg)
        if err != 0:
            raise ConfigError(f"virtual driver {node_id}: jfw_node_init: {fw.error_for(int(err))}")
        if params is not None:
            self.stored = fw.params_to_c(ffi, params, dict(limits or {}))
        else:
            self.stored = ffi.new("jfw_params_t *")
            lib.jfw_params_defaults(self.stored)
        self._rx = ffi.new("jfw_frame_t *")
        self._out = ffi.new("const jfw_frame_t **")
        self.silent = False           # a test's dead driver: receives nothing, sends nothing
        self._boot()

    def _boot(self) -> None:
        err = self.lib.jfw_node_boot(self.node, self.stored, 0, 0, self.clock_us())
        if err != 0:
            raise ConfigError(f"virtual driver {self.node_id}: jfw_node_boot: {fw.error_for(int(err))}")

    def _store_block(self, ctx, block, detail) -> int:
        """PARAM STORE: the stored block of a driver in memory, as a file is joint_fw's; like the
        Linux port it stores only a block that loads back (not the factory block: EMCY 106)."""
        cfg, bad = self.ffi.new("jfw_config_t *"), self.ffi.new("int32_t *")
        if self.lib.jfw_params_load(cfg, block, bad) != 0:
            detail[0] = 0x10000 + bad[0]
            return int(self.lib.JFW_E_PARAM_STORE)
        self.ffi.memmove(self.stored, block, self.ffi.sizeof("jfw_params_t"))
        return 0

    def _load_block(self, ctx, block, detail) -> int:
        """NMT RESET_NODE: the stored block."""
        self.ffi.memmove(block, self.stored, self.ffi.sizeof("jfw_params_t"))
        return 0

    def _outbox(self) -> list[Frame]:
        ffi, lib = self.ffi, self.lib
        n = lib.jfw_node_outbox(self.node, self._out)
        out = [(int(f.can_id), bytes(ffi.buffer(f.data, f.len)), bool(f.fd)) for f in self._out[0][0:n]]
        lib.jfw_node_outbox_done(self.node, 0)
        return [] if self.silent else out

    def on_frame(self, can_id: int, data: bytes, fd: bool) -> list[Frame]:
        if self.silent:
            return []
        f, now = self._rx, self.clock_us()
        f.can_id, f.len, f.fd = can_id, len(data), 1 if fd else 0
        self.ffi.memmove(f.data, data, len(data))
        self.lib.jfw_node_rx(self.node, f, now)          # a STORE or RESET_NODE is served within
        self.lib.jfw_node_process(self.node, now)
        return self._outbox()

    def poll(self) -> list[Frame]:
        if self.silent:
            return []
        self.lib.jfw_node_process(self.node, self.clock_us())
        return self._outbox()

    # what the host would see on the bus, for tests
    @property
    def state(self) -> int:
        return int(self.lib.jfw_node_state(self.node))

    @property
    def error_code(self) -> int:
        return int(self.lib.jfw_node_error_code(self.node))

    @property
    def heartbeat_crc(self) -> int:
        """hb_param_crc32 as the node reports it: the CRC-32 of its held block (the core's)."""
        return int(self.lib.jfw_params_crc32(self.lib.jfw_node_params(self.node)))

    def param(self, index: int) -> int:
        v = self.ffi.new("int64_t *")
        err = self.lib.jfw_param_get(self.lib.jfw_node_params(self.node), index, v)
        if err != 0:
            raise fw.error_for(int(err))
        return int(v[0])

