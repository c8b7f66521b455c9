"""The real ``pacer-curate`` executable on bad inputs and killed runs (a handful of subprocesses).

Exit codes and stderr as a user sees them: one ``error: `` line, no traceback, nothing left beside OUT; a
run killed with SIGKILL mid-write leaves its temporary folder, which the next run removes.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _cli_utils import FAST
from _integrity import assert_faithful_output, copy_base, edit_bytes, edit_info, frames_by_episode

EXE = Path(sys.executable).with_name("pacer-curate")
ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1"}
SLOW_WRITE = """
import sys, time
from pathlib import Path
import pacer_curate.dataset_io as io
marker, args = Path(sys.argv[1]), sys.argv[2:]
original = io.write_curated
def slow(*a, **k):
    result = original(*a, **k)
    marker.write_text("written")
    time.sleep(300)
    return result
io.write_curated = slow
from pacer_curate.cli import main
main(args)
"""

SLOW_WORKERS = """
import os, sys, time
from pathlib import Path
import pacer_curate.consensus as consensus
marker, args = Path(sys.argv[1]), sys.argv[2:] + ["--jobs", "2"]  # 2 workers even on a 1-core machine
consensus._FORK_PAIRS = 0  # fork workers even for this small set
parent, original = os.getpid(), consensus._AlignContext.align_bin
def slow(self, b):
    if os.getpid() != parent:  # in a worker: say so, then take long
        (marker.parent / f"worker-{os.getpid()}").touch()
        marker.write_text("forked")
        time.sleep(300)
    original(self, b)
consensus._AlignContext.align_bin = slow
from pacer_curate.cli import main
main(args)
"""


def cli(*args, timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(EXE), *map(str, args), *FAST], capture_output=True, text=True, env=ENV, timeout=timeout
    )


def assert_one_error_line(proc: subprocess.CompletedProcess, *expected: str) -> str:
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    for text in expected:
        assert text in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize(
    ("base", "mutate", "expected"),
    [
        (
            "v21",
            edit_info(lambda i: i.update(fps="thirty")),
            ['meta/info.json: fps is "thirty"', 'set "fps"'],
        ),
        ("v30", edit_bytes("meta/info.json", lambda b: b[:-40]), ["meta/info.json is not valid JSON"]),
    ],
    ids=["v21-fps-text", "v30-info-truncated"],
)
def test_bad_input_exits_1_with_one_error_line(bases, tmp_path, base, mutate, expected):
    src = copy_base(bases[base], tmp_path, mutate)
    out = tmp_path / "outdir" / "out"
    out.parent.mkdir()
    assert_one_error_line(cli(src, out), str(src), *expected)
    assert list(out.parent.iterdir()) == []


def start_slow_run(src: Path, out: Path, marker: Path, script: str = SLOW_WRITE) -> subprocess.Popen:
    cmd = [sys.executable, "-c", script, str(marker), str(src), str(out), *FAST]
    proc = subprocess.Popen(cmd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 300
    while not marker.exists():
        assert proc.poll() is None, proc.communicate()[1]
        assert time.time() < deadline, "the run never reached the write"
        time.sleep(0.2)
    return proc


def test_a_run_killed_mid_write_leaves_a_temp_folder_that_the_next_run_removes(bases, tmp_path):
    out = tmp_path / "outdir" / "out"
    out.parent.mkdir()
    proc = start_slow_run(bases["v30"], out, tmp_path / "marker")
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    left = [p.name for p in out.parent.iterdir()]
    assert len(left) == 1 and left[0].startswith(f".out.{proc.pid}-") and left[0].endswith(".pacer-tmp")
    assert not out.exists()

    done = cli(bases["v30"], out)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.parent.iterdir()) == ["out"]
    assert_faithful_output(out, frames_by_episode(bases["v30"]))


def test_sigterm_mid_write_cleans_up_and_exits_130(bases, tmp_path):
    out = tmp_path / "outdir" / "out"
    out.parent.mkdir()
    proc = start_slow_run(bases["v21"], out, tmp_path / "marker")
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert list(out.parent.iterdir()) == []


def test_sigterm_while_workers_align_stops_them_and_cleans_up(bases, tmp_path):
    out = tmp_path / "outdir" / "out"
    out.parent.mkdir()
    (tmp_path / "marks").mkdir()
    proc = start_slow_run(bases["v30"], out, tmp_path / "marks" / "marker", SLOW_WORKERS)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err  # neither from the run nor from its workers
    assert list(out.parent.iterdir()) == []
    workers = [int(p.name.split("-")[1]) for p in (tmp_path / "marks").glob("worker-*")]
    assert workers
    for pid in workers:  # stopped and reaped, not left running
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
