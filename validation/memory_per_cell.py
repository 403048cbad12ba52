"""Resident bytes per grid cell of each continuum backend and model (`pdebact.solvers.backends`).

Each case runs in a fresh process: the growth of the peak resident set (``ru_maxrss``) over
`pdebact.build` and three steps of an n² plate, divided by n² (numba compiled beforehand on an
8² plate). ``ru_maxrss`` counts what ``tracemalloc`` misses: SuperLU's factors, pocketfft's
buffers, the interpreter's objects.

Run: ``python -m validation.memory_per_cell 512 spectral fipy`` (sizes, then backends).
"""

from __future__ import annotations

import subprocess
import sys

CHILD = r"""
import gc, resource, sys
import pdebact
n, backend, nonlinear, noise = int(sys.argv[1]), sys.argv[2], sys.argv[3] == "1", sys.argv[4] == "1"
def scene(n):
    effects = {"nutrient_diffusion": {"D": 0.1}, "growth": {"gamma": 1.0},
               "bacteria_diffusion": {"D_B": 5e-4, "nonlinear": nonlinear}}
    if noise:
        effects["noise"] = {"mu": 0.05}
    return pdebact.scene_from_dict({
        "scene": {"kind": "continuum", "t_end": 1.0, "dt": 0.02, "seed": 5},
        "domain": {"Lx": n * 0.05, "Ly": n * 0.05, "nx": n, "ny": n},
        "initial": {"C0": 1.0, "a": 20.0, "b": 1.0}, "effects": effects,
        "output": {"every": 0.5}, "solver": {"backend": backend}}, check_memory=False)
warm = pdebact.build(scene(8)); warm.step(0.02); del warm; gc.collect()
r0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
m = pdebact.build(scene(n))
for _ in range(3):
    m.step(0.02)
r1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(m.backend, m.linear_method, (r1 - r0) * 1024 / n**2)
"""


def measure(n: int, backend: str, nonlinear: bool, noise: bool) -> tuple[str, str, float]:
    args = [str(n), backend, str(int(nonlinear)), str(int(noise))]
    out = subprocess.run([sys.executable, "-c", CHILD, *args], capture_output=True, text=True,
                         check=True).stdout.split()  # fmt: skip
    return out[0], out[1], float(out[2])


MODELS = (("NB", False, False), ("NBNL", True, False), ("sNB", False, True), ("sNBNL", True, True))


def main(argv: list[str]) -> None:
    sizes = [int(a) for a in argv if a.isdigit()] or [512]
    backends = [a for a in argv if not a.isdigit()] or ["spectral", "fipy"]
    for n in sizes:
        for backend in backends:
            for model, nonlinear, noise in MODELS:
                got, method, b = measure(n, backend, nonlinear, noise)
                print(f"{model:6s} {n}²  {got:8s} {method}  {b:6.0f} B/cell", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
