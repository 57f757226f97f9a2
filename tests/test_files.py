"""Output files and folders: atomic writes with the umask's mode, one process per folder."""

import os
import signal
import subprocess
import sys
import time

import pytest

from ac2mpc.errors import ParameterError
from ac2mpc.files import LOCK_NAME, claim_output, release_output, write_json


@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_written_files_follow_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        path = write_json(tmp_path / "a.json", {"x": 1})
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == mode


def test_an_output_folder_must_be_a_creatable_folder(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(ParameterError, match="is a file, not a folder"):
        claim_output(tmp_path / "file")
    with pytest.raises(ParameterError, match="cannot be created"):
        claim_output(tmp_path / "file" / "below")


HOLD = """
import sys, time
from ac2mpc.files import claim_output
claim_output(sys.argv[1])
print("held", flush=True)
time.sleep(60)
"""


def test_a_second_process_is_refused_and_a_dead_ones_lock_taken_over(tmp_path):
    out = tmp_path / "out"
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(out)], stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(ParameterError, match=rf"in use by process {holder.pid}"):
            claim_output(out)
        # the CLI says so in one line, exit 2, before running anything
        res = subprocess.run([sys.executable, "-m", "ac2mpc.cli", "simulate", "--terrain",
                              "rigid", "--duration", "1", "--out", str(out)],
                             capture_output=True, text=True, timeout=120)
        assert res.returncode == 2 and "Traceback" not in res.stderr
        assert len(res.stderr.strip().splitlines()) == 1 and "in use by process" in res.stderr
        assert not (out / "trace.csv").exists()
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    # the killed holder's lock file is still there, its lock is not: taken over
    assert (out / LOCK_NAME).exists()
    t0 = time.perf_counter()
    assert claim_output(out) == out and time.perf_counter() - t0 < 1.0
    assert (out / LOCK_NAME).read_text().strip() == f"process {os.getpid()}"
    release_output(out)


def test_a_killed_writers_partial_files_are_removed_when_the_folder_is_claimed(tmp_path):
    from ac2mpc.files import PARTIAL_SUFFIX, claim_output, release_output, write_json

    out = tmp_path / "run"
    write_json(out / "sub" / "result.json", {"a": 1})
    stale = [out / f".checkpoint.zip.x6iinmju{PARTIAL_SUFFIX}",
             out / "sub" / f".result.json.abcdefgh{PARTIAL_SUFFIX}"]
    for f in stale:  # as a writer killed between mkstemp and its rename leaves them
        f.write_bytes(b"half")
    keep = out / ".hidden.of.the.user"
    keep.write_text("mine")
    # a subfolder another live process holds (a training writing its checkpoint) is left
    import subprocess
    import sys

    busy = out / "busy"
    busy.mkdir()
    writing = busy / f".checkpoint.zip.abcdefgh{PARTIAL_SUFFIX}"
    writing.write_bytes(b"being written")
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from ac2mpc.files "
                               "import claim_output; claim_output(sys.argv[1]); "
                               "print(flush=True); time.sleep(60)", str(busy)],
                              stdout=subprocess.PIPE, text=True)
    try:
        holder.stdout.readline()  # it holds the folder now
        writing.write_bytes(b"being written")  # its own claim cleaned it; it writes again
        claim_output(out)
        assert not any(f.exists() for f in stale)
        assert keep.exists() and (out / "sub" / "result.json").exists()
        assert writing.exists()
    finally:
        holder.kill()
        holder.wait()
    release_output(out)
