"""tests/conformance (an independent client: python-can, cantools and the documents only) run on
a CAN bus: inside User Mode Linux where this kernel has no CAN (host/hil/bus.py), and directly
where a vcan0 exists (then the conformance tests run in the suite itself)."""
from __future__ import annotations

import ast
import io
import subprocess
import sys
from pathlib import Path

import pytest

from host.hil import bus

REPO = Path(__file__).resolve().parent.parent
CONFORMANCE = REPO / "tests" / "conformance"


def test_the_client_imports_nothing_of_the_project():
    # cryptography: AES-CMAC, as a third party computes the MACs of the authenticated bus (issue 23)
    allowed = {"can", "cantools", "cryptography", "pytest", "__future__"} | set(sys.stdlib_module_names)
    for path in CONFORMANCE.glob("*.py"):
        for n in ast.walk(ast.parse(path.read_text())):
            mods = [a.name for a in n.names] if isinstance(n, ast.Import) else \
                [n.module] if isinstance(n, ast.ImportFrom) and n.level == 0 else []
            for m in mods:
                assert m.split(".")[0] in allowed, (path.name, m)


@pytest.mark.hil
@pytest.mark.uml
@pytest.mark.via_bus
def test_the_driver_keeps_its_contract_with_an_independent_client_on_the_bus():
    subprocess.run(["make", "-s", "-C", str(REPO / "firmware" / "port" / "linux")], check=True)
    out = io.BytesIO()
    r = bus.run_on_bus([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--noconftest",
                        "-o", "addopts=-ra", str(CONFORMANCE)], cwd=REPO, out=out, timeout_s=600)
    text = out.getvalue().decode(errors="replace")
    tree = ast.parse((CONFORMANCE / "test_driver_contract.py").read_text())
    n_tests = 0
    for fn in tree.body:
        if isinstance(fn, ast.FunctionDef) and fn.name.startswith("test_"):
            params = [d for d in fn.decorator_list if isinstance(d, ast.Call) and getattr(d.func, "attr", "") == "parametrize"]
            n_tests += len(params[0].args[1].elts) if params else 1
    assert r.returncode == 0, text[-6000:]
    assert f"{n_tests} passed" in text, text[-3000:]       # every test ran: none skipped on the bus
