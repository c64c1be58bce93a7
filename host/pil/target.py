"""Running the vectors: the Cortex-M4 image in QEMU (mps2-an386, semihosting files, -icount) and
the same application built for the build machine under callgrind (x86-64 instruction counts)."""
from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from host.errors import PilError
from host.paths import FW_BUILD

PIL_ELF = FW_BUILD / "m4pil" / "pil.elf"
PIL_HOST = FW_BUILD / "m4pil" / "pil_host"
QEMU = "qemu-system-arm"
MACHINE = "mps2-an386"
# one guest instruction = 2^0 ns of virtual time; sleep=off: a WFI jumps to the next timer event
# at once instead of waiting for it in real time
ICOUNT = "shift=0,sleep=off"


@dataclass(frozen=True)
class Emulator:
    """qemu-system-arm (found on PATH unless given) running an image with semihosting."""
    binary: str
    image: Path = PIL_ELF
    timeout_s: float = 600.0

    def command(self) -> list[str]:
        return [self.binary, "-M", MACHINE, "-nographic", "-monitor", "none", "-serial", "none",
                "-semihosting-config", "enable=on,target=native", "-icount", ICOUNT,
                "-kernel", str(self.image)]

    def run(self, vectors: bytes) -> bytes:
        """The image on `vectors` (pil_in.bin in QEMU's working directory): its pil_out.bin."""
        if not self.image.exists():
            raise PilError(f"{self.image} is missing: run `make pil` (or make -C firmware/port/cortex-m4)")
        with tempfile.TemporaryDirectory(prefix="pil-") as td:
            (Path(td) / "pil_in.bin").write_bytes(vectors)
            try:
                r = subprocess.run(self.command(), cwd=td, capture_output=True, text=True, timeout=self.timeout_s)
            except subprocess.TimeoutExpired as e:
                raise PilError(f"the PIL image did not finish within {self.timeout_s:g} s") from e
            if r.returncode != 0 or "pil: done" not in r.stdout:
                raise PilError(f"the PIL image failed (exit {r.returncode}): {(r.stdout + r.stderr).strip()[-500:]}")
            return (Path(td) / "pil_out.bin").read_bytes()


def find_emulator(image: Path = PIL_ELF) -> Emulator:
    """The emulator, or PilError naming the command that installs it."""
    path = shutil.which(QEMU)
    if path is None:
        raise PilError(f"{QEMU} is not installed: run `make setup` (it installs Debian's qemu-system-arm)")
    return Emulator(path, image)


def run_host(vectors: bytes, exe: Path = PIL_HOST) -> bytes:
    """The build machine's copy of the PIL application on `vectors`: its answer."""
    if not exe.exists():
        raise PilError(f"{exe} is missing: run `make pil`")
    with tempfile.TemporaryDirectory(prefix="pil-host-") as td:
        vin, vout = Path(td) / "in.bin", Path(td) / "out.bin"
        vin.write_bytes(vectors)
        r = subprocess.run([str(exe), str(vin), str(vout)], capture_output=True, text=True)
        if r.returncode != 0:
            raise PilError(f"{exe.name} failed (exit {r.returncode}): {(r.stdout + r.stderr).strip()[-500:]}")
        return vout.read_bytes()


def host_instructions(vectors: bytes, function: str = "jfw_step", exe: Path = PIL_HOST) -> int:
    """x86-64 instructions executed inside `function` while the build machine's copy of the PIL
    application runs `vectors` (valgrind --tool=callgrind --toggle-collect)."""
    if not exe.exists():
        raise PilError(f"{exe} is missing: run `make pil`")
    if shutil.which("valgrind") is None:
        raise PilError("valgrind is not installed: run `make setup`")
    with tempfile.TemporaryDirectory(prefix="pil-cg-") as td:
        vin, vout, cg = Path(td) / "in.bin", Path(td) / "out.bin", Path(td) / "cg.out"
        vin.write_bytes(vectors)
        r = subprocess.run(["valgrind", "--tool=callgrind", f"--toggle-collect={function}",
                            f"--callgrind-out-file={cg}", str(exe), str(vin), str(vout)],
                           capture_output=True, text=True)
        if r.returncode != 0:
            raise PilError(f"callgrind on {exe.name} failed: {r.stderr.strip()[-500:]}")
        m = re.search(r"^(?:summary|totals):\s+(\d+)", cg.read_text(), re.M)
        if not m:
            raise PilError("no totals in the callgrind output")
        return int(m.group(1))
