"""The coverage-guided fuzz job (atheris, libFuzzer) of MAVLink and CAN decode and dispatch, short:
the committed corpus replayed and new inputs tried; and the job failing when a failure is planted."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORPUS = ROOT / "tests" / "fuzz_corpus" / "dispatch"
RUNS = 1500


def _fuzz(tmp_path: Path, *, code: str | None = None) -> subprocess.CompletedProcess[str]:
    work = tmp_path / "corpus"
    shutil.copytree(CORPUS, work)  # libFuzzer adds what it finds to its first directory
    options = [f"-runs={RUNS}", "-max_len=512", "-len_control=0", str(work)]
    if code is None:
        cmd = [sys.executable, "-m", "ukwial.lab.fuzz_atheris", *options]
    else:
        cmd = [sys.executable, "-c", code, *options]
    return subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=280, check=False)


def test_the_committed_corpus_and_new_inputs_raise_nothing(tmp_path):
    assert len(list(CORPUS.iterdir())) >= 100
    proc = _fuzz(tmp_path)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert f"Done {RUNS} runs" in proc.stderr
    inited = next(line for line in proc.stderr.splitlines() if "INITED" in line)
    assert "cov:" in inited  # coverage-guided: the instrumented code reports its edges


def test_the_job_fails_when_dispatch_raises(tmp_path):
    planted = (
        "import sys\n"
        "from autopilot.vehicle import VehicleCore\n"
        "from ukwial.lab import fuzz\n"
        "def boom(self, msg, now_s):\n"
        "    raise RuntimeError('planted')\n"
        "started = fuzz.FuzzSession.__init__\n"
        "def start_then_plant(self, *args, **kwargs):\n"
        "    started(self, *args, **kwargs)  # armed in AUTO first, then every handled message raises\n"
        "    VehicleCore.handle = boom\n"
        "fuzz.FuzzSession.__init__ = start_then_plant\n"
        "sys.argv[0] = 'fuzz'\n"
        "from ukwial.lab.fuzz_atheris import main\n"
        "main()\n"
    )
    proc = _fuzz(tmp_path, code=planted)
    said = proc.stdout + proc.stderr  # atheris prints the exception on stdout, libFuzzer on stderr
    assert proc.returncode != 0
    assert "FuzzFailureError" in said and "failed_" in said and "planted" in said
