"""Cached kernels made from other navsim sources are dropped before any loads.

numba checks only the file of a cached function, so ``navsim.loop.fly_steady`` would keep the
machine code of an older sampler after an edit to the sampler alone. ``drop_stale`` keeps a
stamp of the sources beside each cache folder; checked here in a process of its own with an
empty cache folder (``NUMBA_CACHE_DIR``), so the suite's own cache is not touched.
"""

import os
import subprocess
import sys

from navsim.kernels import sources_stamp

PROBE = """
from pathlib import Path
import navsim.episode  # its import checks the cache folders, writing their stamps
from navsim import kernels
from navsim.loop import fly_steady

folder = Path(fly_steady._cache._cache_path)
stamp = folder / kernels.STAMP
print(stamp.read_text() == kernels.sources_stamp())
for name in ("loop.old-1.py311.nbi", "loop.old-1.py311.0.nbc"):
    (folder / name).write_text("machine code of other sources")
kernels._fresh.clear()
print(kernels.drop_stale())  # the stamp matches: nothing removed
stamp.write_text("other sources")
kernels._fresh.clear()
print(kernels.drop_stale() >= 2, (folder / "loop.old-1.py311.nbi").exists())
print(stamp.read_text() == kernels.sources_stamp())
"""


def test_kernels_cached_from_other_sources_are_removed_and_the_stamp_renewed(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    done = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["True", "0", "True", "False", "True"]


def test_the_stamp_follows_every_source_file(tmp_path):
    source = tmp_path / "pkg" / "module.py"
    source.parent.mkdir()
    source.write_text("x = 1\n")
    first = sources_stamp(tmp_path)
    os.utime(source, ns=(1_000_000_000, 1_000_000_000))  # another modification time
    second = sources_stamp(tmp_path)
    source.write_text("x = 12\n")  # another size
    third = sources_stamp(tmp_path)
    (tmp_path / "pkg" / "notes.txt").write_text("not a source")
    assert len({first, second, third}) == 3 and sources_stamp(tmp_path) == third
