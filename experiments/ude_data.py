"""Datasets for the UDE experiments (paper_direct, paper_ude, generalise, cable_mass).

    python experiments/ude_data.py [--out runs/ude_data] [--only NAME ...] [--group flat|closed_loop|mass ...]

Writes, in the dataset format (see `docs/ude.md` for what each is for):

- `paper_circle.npz`: the paper's circle (seed preset, r = 2 m at 5 m/s), exact
  flatness data, 0–2.5 s every 0.02 s (rigid massless cables, min-norm tensions).
- `paper_circle_closed_loop.npz`: the same circle flown by the geometric controller
  with massless elastic cables (`ElasticCable`: the preset's EA and damping, so the
  cables stretch), recorded with the controller's reference and gains. Not the
  lumped simulator at zero mass: with explicit RK4 its beads need an inertia floor
  (2 × 0.013 kg per cable here), which makes the two end forces differ by 9 %, and a
  massless model cannot fit that.
- `family_*.npz` (training family) and `test_*.npz` (never seen in training):
  circles of several radii and speeds and hover with perturbations (small
  Lissajous excursions) vs figure-8, Lissajous and a circle at another speed.
- `mass_*.npz`: closed-loop truth-simulator records over cable masses 0–0.2 kg
  (train: 0, 0.05, 0.1, 0.2 kg on a circle; held out: 0.075, 0.15 kg on the circle
  and 0.1 kg on a figure-8).
"""

import argparse
import os
import sys

import numpy as np

import udeslung as u
from udeslung.dataset import save_dataset
from udeslung.flatness import generate_dataset
from udeslung.trajectories import Circle, Figure8, Lissajous

DT = 0.02
DURATION = 2.5


def ts(duration=DURATION, dt=DT):
    return np.arange(0.0, duration + 0.5 * dt, dt)


def flat(traj, **kw):
    return generate_dataset(u.presets.seed(), traj, ts(), **kw)


def closed_loop(traj, masses, beads=2, duration=DURATION):
    from udeslung.sweep import cable_mass_sweep

    res = cable_mass_sweep(u.presets.seed(), traj, np.asarray(masses, float), duration=duration,
                           save_dt=DT, beads=beads, batch=len(masses))
    return [res.dataset(b) for b in range(len(masses))]


def hover_wiggle(a, w):
    return Lissajous(amplitude=(a, a, 0.5 * a), omega=(w, 1.3 * w, 1.7 * w), phase=(0.0, 0.5, 1.0))


FLAT = {
    "paper_circle": lambda: flat(Circle(radius=2.0, speed=5.0)),
    "family_circle_r2_v5": lambda: flat(Circle(radius=2.0, speed=5.0)),
    "family_circle_r1_v2": lambda: flat(Circle(radius=1.0, speed=2.0)),
    "family_circle_r2_v3": lambda: flat(Circle(radius=2.0, speed=3.0, phase=1.0)),
    "family_circle_r1.5_v4": lambda: flat(Circle(radius=1.5, speed=4.0, phase=2.0)),
    "family_hover_a": lambda: flat(hover_wiggle(0.3, 2.0)),
    "family_hover_b": lambda: flat(hover_wiggle(0.2, 3.0)),
    "test_figure8": lambda: flat(Figure8(amplitude=2.0, period=5.0)),
    "test_lissajous": lambda: flat(Lissajous(amplitude=(1.0, 1.0, 0.2), omega=(1.0, 2.0, 3.0))),
    "test_circle_r1.5_v3.5": lambda: flat(Circle(radius=1.5, speed=3.5, phase=0.7)),
}

MASS_TRAIN = (0.0, 0.05, 0.1, 0.2)
MASS_TEST = (0.075, 0.15)


GROUPS = ("flat", "closed_loop", "mass")


def group_names() -> dict:
    return {"flat": list(FLAT), "closed_loop": ["paper_circle_closed_loop"],
            "mass": [f"mass_circle_{m:g}" for m in MASS_TRAIN + MASS_TEST] + ["mass_figure8_0.1"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/ude_data")
    ap.add_argument("--only", nargs="*", help="names to (re)generate (default: all missing)")
    ap.add_argument("--group", action="append", choices=GROUPS,
                    help="generate only these groups (repeatable; default all): exact flatness "
                         "records, the closed-loop paper circle, the cable-mass records")
    a = ap.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    in_group = {name: g for g, names in group_names().items() for name in names}
    want = lambda name: (a.group is None or in_group[name] in a.group) and (
        (a.only is None and not os.path.exists(os.path.join(a.out, name + ".npz")))
        or (a.only is not None and name in a.only))
    for name, make in FLAT.items():
        if want(name):
            save_dataset(os.path.join(a.out, name + ".npz"), make())
            print("wrote", name, file=sys.stderr)
    if want("paper_circle_closed_loop"):
        from udeslung.cables import ElasticCable
        from udeslung.sweep import closed_loop_record

        ds = closed_loop_record(u.presets.seed(), Circle(radius=2.0, speed=5.0), ts(), ElasticCable())
        save_dataset(os.path.join(a.out, "paper_circle_closed_loop.npz"), ds)
        print("wrote paper_circle_closed_loop", file=sys.stderr)
    masses = MASS_TRAIN + MASS_TEST
    if any(want(f"mass_circle_{m:g}") for m in masses):
        for m, ds in zip(masses, closed_loop(Circle(radius=1.5, speed=3.0), masses), strict=True):
            save_dataset(os.path.join(a.out, f"mass_circle_{m:g}.npz"), ds)
            print(f"wrote mass_circle_{m:g}", file=sys.stderr)
    if want("mass_figure8_0.1"):
        (ds,) = closed_loop(Figure8(amplitude=1.5, period=4.0), [0.1])
        save_dataset(os.path.join(a.out, "mass_figure8_0.1.npz"), ds)
        print("wrote mass_figure8_0.1", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
