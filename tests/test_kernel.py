"""e2eplan.kernel: a kernel's compilations take a process-exclusive lock beside its cache, so of
two processes meeting a kernel at once one compiles and the other loads what it cached."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

from e2eplan import kernel as kernel_module

KERNELS = textwrap.dedent('''
    import math
    from e2eplan.kernel import kernel

    @kernel()
    def wavy(a):
        s = 0.0
        for i in range(a.shape[0]):
            for j in range(a.shape[1]):
                v = a[i, j]
                s += math.sin(v) * math.cos(2.0 * v) + math.sqrt(abs(v)) - math.exp(-v * v)
        return s
''')

WORKER = textwrap.dedent('''
    import json, os, sys, time
    import numpy as np
    sys.path.insert(0, sys.argv[1])
    import kernels_under_test as k
    ready = os.path.join(sys.argv[1], f"ready.{os.getpid()}")
    open(ready, "w").close()
    while len([n for n in os.listdir(sys.argv[1]) if n.startswith("ready.")]) < 2:  # both imported numba
        time.sleep(0.002)
    k.wavy(np.ones((3, 3)))
    print(json.dumps({"hits": sum(k.wavy.stats.cache_hits.values()), "misses": sum(k.wavy.stats.cache_misses.values())}))
''')


def test_a_type_miss_takes_the_lock_and_a_compiled_call_does_not(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    (tmp_path / "kernels_here.py").write_text(KERNELS)
    monkeypatch.syspath_prepend(str(tmp_path))
    import numba.core.config

    monkeypatch.setattr(numba.core.config, "CACHE_DIR", str(tmp_path / "cache"))
    import kernels_here

    locks = []
    real = kernel_module.fcntl.flock
    monkeypatch.setattr(kernel_module.fcntl, "flock", lambda fd, op: (locks.append(os.readlink(f"/proc/self/fd/{fd}")), real(fd, op)))
    a = np.linspace(-1.0, 1.0, 12).reshape(3, 4)
    first = kernels_here.wavy(a)
    again = kernels_here.wavy(a + 1.0)  # the same types: the compiled code, no lock
    assert len(locks) == 1 and locks[0].endswith("kernels_here.wavy.lock")
    assert Path(locks[0]).parent == Path(kernels_here.wavy._cache._cache_path)
    kernels_here.wavy(a.astype(np.float32))  # a new type: compiled under the lock again
    assert len(locks) == 2
    assert np.isclose(first, kernels_here.wavy.py_func(a)) and np.isclose(again, kernels_here.wavy.py_func(a + 1.0))


def test_of_two_processes_starting_together_one_compiles_and_one_loads(tmp_path):
    (tmp_path / "kernels_under_test.py").write_text(KERNELS)
    (tmp_path / "worker.py").write_text(WORKER)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    procs = [subprocess.Popen([sys.executable, str(tmp_path / "worker.py"), str(tmp_path)], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = []
    for p in procs:
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
        results.append(json.loads(out.strip().splitlines()[-1]))
    assert sorted((r["hits"], r["misses"]) for r in results) == [(0, 1), (1, 0)], results
