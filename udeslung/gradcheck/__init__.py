"""Gradient accuracy: reverse mode, forward mode and finite differences side by side.

A generic engine for any scalar loss `f(θ)` of a PyTree `θ` of float arrays. It
measures, against a reference gradient, every way of obtaining `∇f`:

- automatic differentiation, as `ADMethod`s: reverse mode (`jax.grad`; through
  diffrax with the adjoint the loss was built with: recursive checkpointing or
  backsolve) and forward mode (`jax.jacfwd`; diffrax `ForwardMode`);
- finite differences on the flat parameter vector: `"forward"` (first order,
  `(f(x+h) − f(x))/h`), `"central"` (second order) and `"five_point"` (fourth order,
  `(f(x−2h) − 8f(x−h) + 8f(x+h) − f(x+2h))/12h`), over a sweep of absolute steps h;
- in float64 and float32. The loss must compute in the dtype of the `θ` it receives
  (udeslung enables x64 globally, so a float32 run is requested by casting `θ`
  explicitly; see `cast_floating`).

The reference is float64 reverse mode of a separate `reference_loss` (the same
model at tight solver tolerance), cross-checked against Richardson-extrapolated
central differences of that loss (`richardson_gradient`).

The package knows nothing of the slung load: its losses are any JAX functions. The
UDE losses it is run on are built in `udeslung.ude.problem`.

Modules: `_common` (flat parameter vectors, dtypes, error measures), `_fd` (finite
differences), `_timing` (compiled programs and their wall times), `_audit` (float64
operations left in a float32 program), `_check` (`check_gradients`), `_report`
(Markdown).

Error measures of a gradient `g` against the reference `r` (flat vectors):
`rel_l2 = ‖g − r‖₂/‖r‖₂`, `cosine = g·r/(‖g‖‖r‖)`, `worst = max_i |g_i − r_i| / ‖r‖_∞`
(the worst component, relative to the largest reference component). Timings are
wall seconds per gradient after compilation (`block_until_ready`, one warm-up,
median and minimum of `repeats`; on a shared machine the minimum is the better
estimate of the intrinsic cost), with the compile time (lower + compile) apart.

Finite-difference steps: `h` is absolute. The step actually taken in component i
is `h_i = fl(x_i + h) − x_i` in the run's dtype (so `x_i + h_i` is representable
and the quotient divides by the step really taken); where `h_i = 0` (h below the
resolution of x_i, e.g. h = 1e-10 in float32) the estimate is NaN and reported as
unresolved.
"""

from ._audit import float32_audit as float32_audit
from ._audit import float64_ops as float64_ops
from ._check import ADMethod as ADMethod
from ._check import check_gradients as check_gradients
from ._common import AD_MODES as AD_MODES
from ._common import DEFAULT_STEPS as DEFAULT_STEPS
from ._common import DTYPES as DTYPES
from ._common import FD_SCHEMES as FD_SCHEMES
from ._common import FlatParams as FlatParams
from ._common import cast_floating as cast_floating
from ._common import compare as compare
from ._common import flat_loss as flat_loss
from ._fd import fd_combine as fd_combine
from ._fd import fd_gradient as fd_gradient
from ._fd import fd_points as fd_points
from ._fd import fd_sweep as fd_sweep
from ._fd import richardson_gradient as richardson_gradient
from ._report import adjoint_timing_table as adjoint_timing_table
from ._report import markdown_table as markdown_table
from ._timing import compile_programs as compile_programs
from ._timing import time_compiled as time_compiled
from ._timing import time_gradients as time_gradients
from ._timing import time_python as time_python

__all__ = sorted(name for name in dir() if not name.startswith("_"))
