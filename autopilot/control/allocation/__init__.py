"""Control allocation (docs/spec/allocation.md §9): the demanded force and moment onto the
actuators, under position and rate limits.

Two allocators on the same active-set machinery (Haerkegaard 2002, "Efficient active set
algorithms for solving constrained least squares problems in aircraft control allocation"):

- **WLS** (:func:`solve_wls`, the default of :class:`ActiveSetAllocator`, and the control
  tick's, through :func:`wls.solve_into`)::

      min |W_u (u - u_p)|^2 + gamma |W_v (B u - v)|^2   subject to  lo <= u <= hi

  solved exactly (to rounding) as a bounded least-squares problem; checked against
  ``scipy.optimize.lsq_linear(method="bvls")``. With a finite gamma it does **not** reach
  ``B u = v`` exactly even when v is attainable: the unsaturated residual is
  ``B u - v = -(I + gamma B W_u^-2 B^T W_v^2)^-1 (v - B u_p)``, of order 1/gamma in normalised
  units: 1e-4 to 1e-2 relative with gamma = 1e4 on the test cases, never 1e-9 (that would need
  gamma near 1e11 and more, squaring into the conditioning). That is the price of the
  one-level problem, and it is why the second mode exists.
- **SLS** (:func:`solve_sls`), the prioritised (sequential) problem: exact whenever v is
  attainable (tests: 1e-9 relative), costlier.

Both keep u inside [lo, hi] exactly: inputs in the working set sit on their bound bit for bit,
free ones are clipped by at most an ulp of rounding. Both accept rank-deficient B and zero
columns (W_u > 0 makes every subproblem well posed); only bad input raises ``ValueError``
(shapes, NaN/inf, lo > hi, non-positive W_u, negative W_v, gamma <= 0).

Modules: ``active_set`` (the result type, checks, and the compiled pieces both share),
``linalg`` (LU and QR), ``wls``, ``sls``, ``allocator`` (:class:`ActiveSetAllocator`) and
``problem`` (the control tick's problem: the linearised physical actuators).
"""

from autopilot.control.allocation.active_set import AllocationResult
from autopilot.control.allocation.allocator import ActiveSetAllocator
from autopilot.control.allocation.sls import solve_sls
from autopilot.control.allocation.wls import solve_wls

__all__ = ["AllocationResult", "ActiveSetAllocator", "solve_sls", "solve_wls"]
