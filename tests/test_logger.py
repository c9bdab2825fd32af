"""progress.csv: SB3's columns, written whole and atomically at every dump, so that a run killed
at any moment leaves a file of whole rows, and a resumed run keeps the rows it asks for."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np

from gpslab.logger import AtomicCSVOutputFormat, make_logger


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_columns_grow_and_values_are_quoted_as_sb3_writes_them(tmp_path):
    lg = make_logger(tmp_path, verbose=0)
    assert any(isinstance(f, AtomicCSVOutputFormat) for f in lg.output_formats)
    lg.record("train/cost", 1.5)
    lg.dump(step=1)
    lg.record("train/cost", 2.5)
    lg.record("note", 'a, "b"')  # a new key: the earlier row gets an empty cell
    lg.dump(step=2)
    rows = _rows(tmp_path / "progress.csv")
    assert rows == [{"train/cost": "1.5", "note": ""}, {"train/cost": "2.5", "note": 'a, "b"'}]
    # no handle is kept open on the file, and no temporary file is left beside it
    assert sorted(p.name for p in tmp_path.iterdir() if "progress" in p.name) == ["progress.csv"]


def test_a_resumed_logger_keeps_the_rows_asked_for(tmp_path):
    lg = make_logger(tmp_path, verbose=0)
    for i in range(5):
        lg.record("i", i)
        lg.dump(step=i)
    lg2 = make_logger(tmp_path, verbose=0, keep_rows=3)  # rows 3 and 4 came after a checkpoint
    assert [r["i"] for r in _rows(tmp_path / "progress.csv")] == ["0", "1", "2"]
    lg2.record("i", 3)
    lg2.record("extra", 7.0)
    lg2.dump(step=3)
    assert [(r["i"], r["extra"]) for r in _rows(tmp_path / "progress.csv")] == \
        [("0", ""), ("1", ""), ("2", ""), ("3", "7.0")]
    make_logger(tmp_path, verbose=0)  # a fresh run in the same folder starts the file afresh
    assert _rows(tmp_path / "progress.csv") == []


def test_killed_at_random_moments_the_file_holds_only_whole_rows(tmp_path):
    """A writer dumping as fast as it can, a new column every 7 rows (SB3's own writer rewrites
    the file in place then), is SIGKILLed at random moments; each time the file parses into
    whole rows 0..k-1, and the next writer resumes from them."""
    script = tmp_path / "writer.py"
    script.write_text(textwrap.dedent("""
        import sys
        from gpslab.logger import make_logger
        folder, start = sys.argv[1], int(sys.argv[2])
        lg = make_logger(folder, verbose=0, formats=["csv"], keep_rows=start)
        i = start
        while True:
            lg.record("i", i)
            lg.record(f"col{i // 7}", float(i))
            lg.record("pad", "x" * 200)
            lg.dump(step=i)
            i += 1
    """))
    path = tmp_path / "progress.csv"
    rng = np.random.default_rng(0)
    start, seen = 0, []
    for _ in range(4):
        proc = subprocess.Popen([sys.executable, str(script), str(tmp_path), str(start)])
        deadline = time.time() + 120
        while (not path.exists() or len(_rows(path)) <= start + 5) and time.time() < deadline:
            time.sleep(0.02)
        time.sleep(float(rng.uniform(0.0, 0.3)))
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        rows = _rows(path)
        assert [int(r["i"]) for r in rows] == list(range(len(rows)))
        for r in rows:
            assert None not in r and None not in r.values() and r["pad"] == "x" * 200
            assert r[f"col{int(r['i']) // 7}"] == f"{float(r['i'])}"
        assert len(rows) > start
        seen.append(len(rows))
        start = len(rows)
    assert seen == sorted(seen) and len(set(seen)) == len(seen)
    make_logger(tmp_path, verbose=0, formats=["csv"], keep_rows=start)  # resumed once more
    assert [p.name for p in tmp_path.iterdir() if "progress" in p.name] == ["progress.csv"]
