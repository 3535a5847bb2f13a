"""The stateful allocator: each solve warm-starts from the previous solution and working set."""

from __future__ import annotations

import math

import numpy as np

from autopilot.control.allocation import active_set as A
from autopilot.control.allocation.sls import sls
from autopilot.control.allocation.wls import solve_arrays


class ActiveSetAllocator:
    """Stateful allocator: warm-starts each solve from the previous solution and working set.

    Parameters
    ----------
    mode : {"wls", "sls"}
        ``"wls"``: :func:`solve_wls`; ``"sls"``: :func:`solve_sls` (exact when attainable).
    gamma : float
        WLS weight of the virtual-control error (ignored by ``"sls"``).
    max_iter : int
        Iteration bound per solve: it sets the worst-case time (one small linear solve per
        WLS iteration, one SVD per SLS iteration; costs in BENCHMARKS.md). On running out the
        best feasible point so far is returned with ``converged=False``.
    W_u, W_v : array_like, optional
        Default weights, shapes (n,) and (k,); a call may override them.
    """

    def __init__(
        self,
        *,
        mode: str = "wls",
        gamma: float = 1e4,
        max_iter: int = 100,
        W_u: np.ndarray | None = None,
        W_v: np.ndarray | None = None,
    ) -> None:
        if mode not in ("wls", "sls"):
            raise ValueError(f"mode must be 'wls' or 'sls', got {mode!r}")
        if not (math.isfinite(gamma) and gamma > 0.0):
            raise ValueError(f"gamma must be finite and > 0, got {gamma}")
        if max_iter < 1:
            raise ValueError(f"max_iter must be >= 1, got {max_iter}")
        self.mode = mode
        self.gamma = float(gamma)
        self.max_iter = int(max_iter)
        self._W_u = None if W_u is None else np.array(W_u, dtype=float)
        self._W_v = None if W_v is None else np.array(W_v, dtype=float)
        A.validate_weights(self._W_u, self._W_v)
        self._last: A.AllocationResult | None = None
        # Warm start: previous u and working set (WLS updates them in place).
        self._u: np.ndarray | None = None
        self._ws: np.ndarray | None = None

    @property
    def last(self) -> A.AllocationResult | None:
        """The previous result (the warm start of the next solve), or None."""
        return self._last

    def reset(self) -> None:
        """Forget the warm start (the next solve starts cold, from the middle of the box)."""
        self._last = None
        self._u = None
        self._ws = None

    def solve(
        self,
        B: np.ndarray,
        v: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        u_p: np.ndarray | None = None,
        W_u: np.ndarray | None = None,
        W_v: np.ndarray | None = None,
    ) -> A.AllocationResult:
        """Allocate ``v``; same arguments and result as :func:`solve_wls` (shapes (k, n),
        (k,), (n,), (n,), (n,), (n,), (k,)). Warm-starts when the previous solve had the same n.
        """
        # The constructor's weights were checked once; a call's own weights are checked here.
        check = W_u is not None or W_v is not None
        W_u = self._W_u if W_u is None else W_u
        W_v = self._W_v if W_v is None else W_v
        arrays = A.as_arrays(B, v, lo, hi, u_p, W_u, W_v)
        n = arrays[0].shape[1]
        warm = self._u is not None and self._u.shape[0] == n
        if self.mode == "wls":
            # Values are checked inside the compiled solve (before anything is changed).
            u = self._u if warm else np.empty(n)
            ws = self._ws if warm else np.zeros(n)
            res = solve_arrays(*arrays, check, self.gamma, u, ws, warm, self.max_iter)
        else:
            if A.bad_values(*arrays, check):
                A.raise_bad_values(*arrays, check)
            u0, ws0 = (self._u, self._ws) if warm else (None, None)
            res, ws = sls(*arrays, u0, ws0, self.max_iter)
            u = res.u
        self._last = res
        self._u = u
        self._ws = ws
        return res
