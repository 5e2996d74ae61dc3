"""`check_gradients`: every gradient method of a loss measured against a reference."""

import dataclasses
import math
from collections.abc import Callable, Sequence

import jax.numpy as jnp
import numpy as np

from .._validate import integer
from ..errors import ConfigError
from ._common import AD_MODES, DEFAULT_STEPS, DTYPES, FD_SCHEMES, FlatParams, _jsonable, compare
from ._fd import _batched_eval, _richardson, _sweep, fd_combine, fd_points
from ._timing import _compile_cached, _program, compile_programs, time_gradients, time_python


@dataclasses.dataclass(frozen=True)
class ADMethod:
    """One automatic-differentiation method: `loss(θ)` differentiated with `mode`
    (`"reverse"`: `jax.grad`, `"forward"`: `jax.jacfwd`). For a diffrax loss, build
    `loss` with the matching adjoint (`SolverConfig(adjoint=...)`; forward mode needs
    `adjoint="forward"`). `dtypes`: the dtypes to measure it in (None: all of the
    check's)."""

    name: str
    loss: Callable
    mode: str = "reverse"
    dtypes: tuple | None = None

    def __post_init__(self):
        if self.mode not in AD_MODES:
            raise ConfigError(f"ADMethod.mode: expected one of {AD_MODES}, got {self.mode!r}")
        if self.dtypes is not None and any(d not in DTYPES for d in self.dtypes):
            raise ConfigError(f"ADMethod.dtypes: expected None or a subset of {tuple(DTYPES)}, "
                             f"got {self.dtypes!r}")
        if not self.name:
            raise ConfigError("ADMethod.name: must be non-empty")

    def measured_in(self, dtype: str) -> bool:
        return self.dtypes is None or dtype in self.dtypes


def check_gradients(
    theta,
    *,
    methods: Sequence[ADMethod],
    fd_loss: Callable | None,
    reference_loss: Callable,
    steps: Sequence[float] = DEFAULT_STEPS,
    dtypes: Sequence[str] = ("float64", "float32"),
    richardson_h0: float | Sequence[float] = (1e-2, 1e-3, 1e-4),
    richardson_levels: int = 4,
    repeats: int = 5,
    fd_repeats: int = 1,
    batch: int = 64,
    time_sequential_fd: bool = True,
    progress: Callable[[str], None] | None = None,
    cache: dict | None = None,
    compile_workers: int = 1,
    fd_threads: int = 1,
) -> dict:
    """Measure every gradient method of a scalar loss at `θ` against the reference.

    **Arguments:**

    - `theta`: PyTree of float arrays, the point (p parameters in all).
    - `methods`: AD methods to measure (each in every dtype of `dtypes`).
    - `fd_loss`: the loss for finite differences (None: no FD); usually the same
      model and solver settings as the methods.
    - `reference_loss`: the loss whose float64 reverse-mode gradient is the
      reference (same model at tight solver tolerance; may be one of the methods'
      losses, then it is compiled once).
    - `steps`: FD steps h (absolute). `dtypes`: subset of `"float64"`, `"float32"`.
    - `richardson_h0`, `richardson_levels`: the Richardson cross-check; with several
      starting steps h0 the one with the smallest own error estimate (the difference
      of the tableau's last two diagonal entries, which does not use the reference)
      is kept, since too large an h0 is outside the asymptotic range of a loss with
      strong high-order curvature and too small an h0 is dominated by round-off.
    - `repeats`: timing repeats for AD gradients and the loss; `fd_repeats` for FD
      gradients. `batch`: vmap chunk for FD evaluations (rows per call).
    - `time_sequential_fd`: also time a float64 central-difference gradient as 2p
      separate calls of the compiled loss (how a finite-difference package runs).
    - `cache`: a dict kept across calls at several points θ of the same structure
      (same loss objects) so that each function is compiled once; the compile time
      reported is the first one.
    - `compile_workers`: every program of the check (reference, AD methods, losses,
      vmapped finite-difference losses) is compiled first, this many at a time
      (`compile_programs`), then everything is measured.
    - `fd_threads`: vmapped finite-difference calls run this many at a time
      (threads) in the Richardson cross-check and the step sweep, which are not
      timed; the timed FD gradients (their rows' `time_s`) run one call at a time.

    Returns a JSON-ready dict (NaN as None): `n_params`, `reference`, `methods` (one
    row per method and dtype; FD rows at their best step), `fd_sweep` (every step),
    `timing` (loss evaluation, sequential FD, `round_robin`: the float64 loss and AD
    gradients timed by `time_gradients`, and `ratios` / `ratios_min`: AD gradient
    over one loss evaluation from that round-robin timing (median of same-round
    ratios / ratio of minima), FD over the fastest reverse-mode gradient (its
    round-robin median / minimum where the round robin ran, else its own timing)).
    """
    say = progress or (lambda msg: None)
    for d in dtypes:
        if d not in DTYPES:
            raise ConfigError(f"dtypes: expected a subset of {tuple(DTYPES)}, got {d!r}")
    steps = [float(h) for h in steps]
    if not steps or any(not h > 0 for h in steps):
        raise ConfigError(f"steps: need at least one step, all > 0, got {steps}")
    h0s = [float(h) for h in (richardson_h0 if isinstance(richardson_h0, Sequence) else [richardson_h0])]
    if not h0s or any(not h > 0 for h in h0s) or richardson_levels < 2:
        raise ConfigError(f"richardson_h0/levels: need steps h0 > 0 and levels >= 2, got {richardson_h0}, "
                         f"{richardson_levels}")
    fd_threads = integer("fd_threads", fd_threads, 1)
    flat = FlatParams(theta)
    p = flat.size
    xs = {d: flat.x0.astype(DTYPES[d]) for d in ("float64", *dtypes)}
    chunk = max(1, min(int(batch), p + 1))
    cache = {} if cache is None else cache
    results: dict = {}

    def program(kind, loss, dname):
        """Compiled once per (function, dtype) across calls sharing `cache`."""
        build, x = _program(kind, loss, flat, dname)
        return _compile_cached(cache, kind, loss, flat, dname, x, build)

    def compiled(kind, loss, dname):
        fn, c = program(kind, loss, dname)
        return fn, c, time_python(lambda: fn(xs[dname]), repeats=repeats)

    def ad(loss, mode, dname):
        key = (id(loss), mode, dname)
        if key not in results:
            fn, c, t = compiled(mode, loss, dname)
            results[key] = (np.asarray(fn(xs[dname])), c, t)
        return results[key]

    def evaluator(loss, dname, threads=1):
        return _batched_eval(None, chunk, program(("vmap", chunk), loss, dname)[0], threads=threads)

    plan = [("reverse", reference_loss, "float64"), ("loss", reference_loss, "float64"),
            (("vmap", chunk), reference_loss, "float64")]
    for dname in dtypes:
        plan += [(m.mode, m.loss, dname) for m in methods if m.measured_in(dname)]
        if fd_loss is not None:
            plan += [("loss", fd_loss, dname), (("vmap", chunk), fd_loss, dname)]
    compile_programs(cache, flat, plan, workers=compile_workers, progress=say)

    say(f"reference: float64 reverse mode of the reference loss ({p} parameters)")
    ref, ref_c, ref_t = ad(reference_loss, "reverse", "float64")
    ref = ref.astype(np.float64)
    if not np.all(np.isfinite(ref)) or not np.any(ref != 0):
        raise ConfigError("reference gradient is not finite or is zero: cannot measure relative errors")
    say(f"reference: Richardson central differences (h0 = {h0s}, {richardson_levels} levels)")
    tried = []
    for h0 in h0s:
        g_r, e_r = _richardson(evaluator(reference_loss, "float64", fd_threads), xs["float64"], h0,
                               richardson_levels)
        est = float(np.linalg.norm(e_r) / np.linalg.norm(g_r)) if np.all(np.isfinite(g_r)) else math.inf
        tried.append((est, h0, g_r))
    rich_est, rich_h0, rich = min(tried, key=lambda z: z[0])
    reference = {
        "method": "reverse mode, float64, reference loss",
        "loss": float(program("loss", reference_loss, "float64")[0](xs["float64"])),
        "norm": float(np.linalg.norm(ref)),
        "gradient": ref.tolist(),
        "compile_s": ref_c, "time_s": ref_t[0], "time_min_s": ref_t[1],
        "richardson": {"h0": rich_h0, "levels": richardson_levels, "error_estimate_rel": rich_est,
                       "tried": [{"h0": h, "error_estimate_rel": e, **compare(g, ref)} for e, h, g in tried],
                       **compare(rich, ref)},
    }

    rows = []
    timing = {}
    loss_fns = {}
    for dname in dtypes:
        for m in methods:
            if not m.measured_in(dname):
                continue
            say(f"{m.name}: {m.mode} mode, {dname}")
            g, c, t = ad(m.loss, m.mode, dname)
            rows.append({"name": m.name, "kind": m.mode, "dtype": dname, "step": None, "scheme": None,
                         "time_s": t[0], "time_min_s": t[1], "compile_s": c, **compare(g, ref)})
        if fd_loss is not None:
            fn, c, t = compiled("loss", fd_loss, dname)
            loss_fns[dname] = fn
            timing[f"loss_{dname}_s"], timing[f"loss_{dname}_min_s"] = t
            timing[f"loss_{dname}_compile_s"] = c
            timing[f"loss_value_{dname}"] = float(fn(xs[dname]))

    sweep = {}
    if fd_loss is not None:
        for dname in dtypes:
            say(f"finite differences, {dname}: {len(steps)} steps × {4 * p} evaluations")
            x = xs[dname]
            ev = evaluator(fd_loss, dname)
            fd = _sweep(evaluator(fd_loss, dname, fd_threads), loss_fns[dname](x), x, steps)
            sweep[dname] = {}
            for scheme in FD_SCHEMES:
                errs = [compare(g, ref) for g in fd[scheme]]
                rel = [e["rel_l2"] for e in errs]
                finite = [i for i, r in enumerate(rel) if math.isfinite(r)]
                best = min(finite, key=lambda i: rel[i]) if finite else None
                sweep[dname][scheme] = {
                    "steps": steps, "rel_l2": rel, "cosine": [e["cosine"] for e in errs],
                    "worst": [e["worst"] for e in errs],
                    "best_step": steps[best] if best is not None else None,
                    "best_rel_l2": rel[best] if best is not None else None,
                }
                if best is None:
                    continue
                pts, hv = fd_points(x, steps[best], scheme)
                fd_t = time_python(lambda pts=pts, hv=hv, ev=ev, scheme=scheme:
                                   fd_combine(ev(pts), hv, scheme), repeats=fd_repeats)
                rows.append({"name": f"fd-{scheme}", "kind": "finite-difference", "dtype": dname,
                             "step": steps[best], "scheme": scheme, "time_s": fd_t[0], "time_min_s": fd_t[1],
                             "compile_s": None, **errs[best]})
        if time_sequential_fd:
            f = loss_fns.get("float64") or program("loss", fd_loss, "float64")[0]
            h = sweep.get("float64", {}).get("central", {}).get("best_step") or 1e-6
            pts, hv = fd_points(xs["float64"], h, "central")
            pts_list = list(pts)
            say(f"central differences as {len(pts_list)} sequential loss calls")
            seq = time_python(lambda: fd_combine(jnp.stack([f(q) for q in pts_list]), hv, "central"),
                              repeats=fd_repeats)
            timing["fd_central_sequential_float64_s"], timing["fd_central_sequential_float64_min_s"] = seq

    f64 = [r for r in rows if r["dtype"] == "float64"]
    rr = None
    if fd_loss is not None and "float64" in dtypes and any(r["kind"] in AD_MODES for r in f64):
        say(f"timing the loss and the float64 AD gradients round-robin ({repeats} rounds)")
        rr = time_gradients(theta, {"loss": (fd_loss, "value"),
                                    **{m.name: (m.loss, m.mode) for m in methods
                                       if m.measured_in("float64")}},
                            repeats=repeats, cache=cache)
        timing["round_robin"] = rr
    for stat, suffix in (("ratios", "s"), ("ratios_min", "min_s")):
        ratios = {}
        key = f"time_{suffix}"
        for r in f64:
            if r["kind"] in AD_MODES and rr is not None:
                ratios[f"{r['name']}_over_loss"] = rr["functions"][r["name"]]["ratio" if suffix == "s"
                                                                             else "ratio_min"]
        # reverse-mode time: the round-robin timing where it ran (warmed up, every round
        # beside the loss; the row's own timing follows its compile directly)
        rev = [rr["functions"][r["name"]]["median_s" if suffix == "s" else "min_s"]
               if rr is not None and r["name"] in rr["functions"] else r[key]
               for r in f64 if r["kind"] == "reverse"]
        if rev:
            cen = [r[key] for r in f64 if r["name"] == "fd-central"]
            if cen:
                ratios["fd_central_batched_over_reverse"] = cen[0] / min(rev)
            seq = timing.get(f"fd_central_sequential_float64_{suffix}")
            if seq:
                ratios["fd_central_sequential_over_reverse"] = seq / min(rev)
        timing[stat] = ratios
    return _jsonable({"n_params": p, "reference": reference, "methods": rows, "fd_sweep": sweep,
                      "timing": timing})
