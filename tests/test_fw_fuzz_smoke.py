"""A few seconds of each libFuzzer harness (firmware/fuzz/, `make -C firmware fuzz` runs them
longer): the parameter loader + step, the E2E check + the DBC unpack functions, the Linux port's
parameter-file parser, and the node layer's receive path on arbitrary frames, under ASan and
UBSan, from the committed seeds in tests/fuzz/. Skipped where clang's libFuzzer is missing."""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FW = ROOT / "firmware"
SEEDS = ROOT / "tests" / "fuzz"
HARNESSES = {"params": "fuzz_params", "e2e_can": "fuzz_e2e", "param_file": "fuzz_param_file",
             "node_rx": "fuzz_node_rx"}
SECONDS = 4


def clean_env() -> dict[str, str]:
    """No sanitizer runtime preloaded (make test-sanitize preloads gcc's libasan into python):
    the fuzzers carry clang's own."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("LD_PRELOAD", "ASAN_OPTIONS", "UBSAN_OPTIONS", "FLEXJOINT_FW_LIB")}
    return env


def have_libfuzzer() -> str | None:
    clang = shutil.which("clang")
    if clang is None:
        return "clang not installed"
    r = subprocess.run([clang, "-print-file-name=libclang_rt.fuzzer-x86_64.a"], capture_output=True, text=True,
                       env=clean_env())
    path = r.stdout.strip()
    if r.returncode != 0 or not path or not Path(path).is_absolute() or not Path(path).exists():
        # newer layouts: ask the driver to link a trivial fuzzer
        probe = subprocess.run([clang, "-fsanitize=fuzzer", "-x", "c", "-", "-o", os.devnull],
                               input="int LLVMFuzzerTestOneInput(const char*d,unsigned long n){return 0;}",
                               capture_output=True, text=True, env=clean_env())
        if probe.returncode != 0:
            return "clang's libFuzzer runtime (libclang-rt-dev) not installed"
    return None


@pytest.fixture(scope="module")
def fuzzers():
    why = have_libfuzzer()
    if why:
        pytest.skip(why)
    r = subprocess.run(["make", "-C", str(FW), "fuzz-build"], capture_output=True, text=True, env=clean_env(),
                       timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    return {h: FW / "build" / "fuzz" / exe for h, exe in HARNESSES.items()}


@pytest.mark.parametrize("harness", list(HARNESSES))
def test_fuzzer_runs_clean(fuzzers, harness, tmp_path):
    seeds = SEEDS / harness
    assert seeds.is_dir() and any(seeds.iterdir()), f"seed corpus {seeds} missing"
    corpus = tmp_path / "corpus"
    corpus.mkdir()
    r = subprocess.run([str(fuzzers[harness]), f"-max_total_time={SECONDS}", "-timeout=10",
                        "-rss_limit_mb=2048", "-print_final_stats=1", f"-artifact_prefix={tmp_path}/",
                        str(corpus), str(seeds)],
                       capture_output=True, text=True, env=clean_env(), timeout=SECONDS + 120)
    assert r.returncode == 0, r.stderr[-4000:]
    execs = [ln for ln in r.stderr.splitlines() if ln.startswith("stat::number_of_executed_units")]
    assert execs and int(execs[0].split(":")[-1]) > 1000, r.stderr[-2000:]
    assert not list(tmp_path.glob("crash-*")) and not list(tmp_path.glob("leak-*"))
