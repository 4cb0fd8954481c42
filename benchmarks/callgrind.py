"""Instruction counts of the compiled kernel under callgrind (repeatable under load).

``python benchmarks/callgrind.py NAME SRC CASE DURATION WORKDIR`` (CASE ``circle`` or ``ring``):
runs the case once under ``valgrind --tool=callgrind --instr-atstart=no`` with the source tree
``SRC``, switches instrumentation on after the warm-up (``callgrind_control -i on``) and prints
the instructions of the JIT code (callgrind's object ``???``) and of libm. The kernels are
built for ``NUMBA_CPU_NAME=skylake`` (valgrind has no AVX-512) in ``WORKDIR/cache-NAME``;
compile them first outside valgrind (run the script once with a short duration, or the same
environment without valgrind), else the compile happens under valgrind.
"""

from __future__ import annotations

import collections
import os
import re
import subprocess
import sys

CHILD = r"""
import sys, flatform
from flatform import Scenario
case = sys.argv[1]; T = float(sys.argv[2])
def sc(**kw):
    return Scenario.model_validate(kw)
if case == "circle":
    s = sc(team={"n_agents": 1, "vehicle": {"preset": "crazyflie"}}, graph={"kind": "edges", "edges": []}, leaders=[0],
            formation={"shape": "explicit", "offsets": [[0.0, 0.0]]}, reference={"kind": "circle", "radius": 2.0, "omega": 0.5},
            controller={"law": "exact", "gains": {"preset": "bandwidth", "bandwidth": 2.0}}, observer={"gains": "bandwidth", "bandwidth": 8.0},
            feedforward={"mode": "observer"}, sim={"duration": T, "dt_physics": 0.001, "control_period": 0.02})
elif case == "ring":
    s = sc(team={"n_agents": 1000}, graph={"kind": "ring"}, leaders=[0], formation={"shape": "polygon", "scale": 1000 / 6.0},
          reference={"kind": "hover", "position": [0.0, 0.0, 1.0]}, controller={"law": "exact", "gains": {"preset": "bandwidth", "bandwidth": 1.0}},
          observer={"gains": "bandwidth", "bandwidth": 5.0}, feedforward={"mode": "observer"},
          sim={"duration": T, "dt_physics": 0.001, "control_period": 0.02, "parallel": "off", "record_estimates": False})
import inspect
run = (lambda s: flatform.simulate(s, warn=False)) if "warn" in inspect.signature(flatform.simulate).parameters else flatform.simulate
run(s.with_overrides({"sim.duration": 0.04}))
print("ready", flush=True)
sys.stdin.readline()
print(run(s).status, flush=True)
"""


def main() -> None:
    """Run one case under callgrind and print its instruction counts."""
    tree, src, case, T, work = sys.argv[1:6]
    child = os.path.join(work, "callgrind_child.py")
    with open(child, "w") as f:
        f.write(CHILD)
    out = os.path.join(work, f"cg-{tree}-{case}{T}.out")
    env = {**os.environ, "NUMBA_CPU_NAME": "skylake", "NUMBA_CACHE_DIR": os.path.join(work, f"cache-{tree}"), "PYTHONHASHSEED": "0", "PYTHONPATH": src}
    p = subprocess.Popen(
        ["valgrind", "--tool=callgrind", "--instr-atstart=no", f"--callgrind-out-file={out}", sys.executable, child, case, T],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env=env,
    )
    line = p.stdout.readline()
    assert line.startswith("ready"), line
    subprocess.run(["callgrind_control", "-i", "on", str(p.pid)], check=True, capture_output=True)
    p.stdin.write("go\n")
    p.stdin.flush()
    print(p.stdout.readline().strip())
    p.wait()
    # sum Ir per object file
    ann = subprocess.run(["callgrind_annotate", "--inclusive=no", "--threshold=100", out], capture_output=True, text=True).stdout
    tot = collections.Counter()
    for l in ann.splitlines():
        m = re.match(r"\s*([\d,]+) \([^)]*\)\s+(.*)\[(.*)\]\s*$", l)
        if m:
            obj = m.group(3).split("/")[-1]
            tot[obj] += int(m.group(1).replace(",", ""))
    print(tree, case, T, "jit(???)", tot["???"], "libm", sum(v for k, v in tot.items() if k.startswith("libm")), "all", sum(tot.values()))


if __name__ == "__main__":
    main()
