"""IPOPT (through CasADi) over the input's coefficients, with the criterion and state limits as callbacks.

The criterion and the aggregated state limits are numpy functions with exact
gradients (:class:`~idkit.experiment.fisher.FisherEngine` forward and reverse
passes); they enter CasADi's ``nlpsol`` as one :class:`casadi.Callback` whose
Jacobian is another callback, so IPOPT sees exact first derivatives (the
Hessian is IPOPT's limited-memory quasi-Newton approximation).  Amplitude and
rate limits are linear constraints ``lo <= A z <= hi`` given to CasADi
directly.
"""
from __future__ import annotations

from typing import Callable

import casadi as ca
import numpy as np

__all__ = ["ipopt_minimize"]

FunJac = Callable[[np.ndarray], np.ndarray]


class _Jacobian(ca.Callback):
    def __init__(self, name: str, nz: int, nout: int, fun_jac: FunJac, opts: dict) -> None:
        ca.Callback.__init__(self)
        self.nz, self.nout, self.fun_jac = nz, nout, fun_jac
        self.construct(name, opts)

    def get_n_in(self) -> int:
        return 2

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.nz, 1) if i == 0 else ca.Sparsity.dense(self.nout, 1)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.nout, self.nz)

    def eval(self, arg: list) -> list:
        return [ca.DM(self.fun_jac(np.array(arg[0]).ravel()))]


class _Values(ca.Callback):
    def __init__(self, name: str, nz: int, nout: int, fun_jac: FunJac, jac_fun: FunJac) -> None:
        ca.Callback.__init__(self)
        self.nz, self.nout, self.fun_jac, self.jac_fun = nz, nout, fun_jac, jac_fun
        self._jac: _Jacobian | None = None  # the Python object must outlive the solver
        self.construct(name, {})

    def get_n_in(self) -> int:
        return 1

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.nz, 1)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.nout, 1)

    def eval(self, arg: list) -> list:
        return [ca.DM(self.fun_jac(np.array(arg[0]).ravel()))]

    def has_jacobian(self) -> bool:
        return True

    def get_jacobian(self, name: str, inames: list, onames: list, opts: dict) -> ca.Function:
        self._jac = _Jacobian(name, self.nz, self.nout, self.jac_fun, opts)
        return self._jac


def ipopt_minimize(fun: FunJac, jac: FunJac, n_nonlinear: int, z0: np.ndarray, lbz: np.ndarray, ubz: np.ndarray,
                   A: np.ndarray, lo: np.ndarray, hi: np.ndarray, *, max_iter: int = 60,
                   on_iteration: Callable[[], None] | None = None) -> dict[str, object]:
    """Minimise ``v[0]`` subject to ``v[1:] <= 0`` and ``lo <= A z <= hi``, ``lbz <= z <= ubz``.

    Parameters
    ----------
    fun, jac : callable
        ``z -> v`` with ``v = [objective, nonlinear constraints...]`` of length
        ``1 + n_nonlinear``, and ``z -> dv/dz``.
    n_nonlinear : int
        Number of nonlinear constraints ``v[1:] <= 0``.
    z0 : ndarray
        Start (should be feasible).
    lbz, ubz : ndarray
        Bounds of ``z``.
    A, lo, hi : ndarray
        Linear constraints.
    max_iter : int
        IPOPT iterations.
    on_iteration : callable, optional
        Called at each Jacobian evaluation (one per IPOPT iteration).

    Returns
    -------
    dict
        ``z`` and IPOPT's ``status`` and ``iterations`` (not trusted: the caller
        re-checks everything at ``z``).

    Raises
    ------
    BaseException
        What a callback raised, or ``KeyboardInterrupt`` when IPOPT was
        interrupted (Ctrl-C, SIGTERM): CasADi would otherwise return the
        interrupted point with a status.
    """
    nz = int(z0.size)
    raised: list[BaseException] = []  # CasADi turns a callback's exception (Ctrl-C, SIGTERM) into a solver status

    def guarded(f: FunJac) -> FunJac:
        def call(z: np.ndarray) -> np.ndarray:
            try:
                return f(z)
            except BaseException as e:
                raised.append(e)
                raise

        return call

    def jac_counted(z: np.ndarray) -> np.ndarray:
        if on_iteration is not None:
            on_iteration()
        return jac(z)

    core = _Values("ed_core", nz, 1 + n_nonlinear, guarded(fun), guarded(jac_counted))
    z = ca.MX.sym("z", nz)
    v = core(z)
    g = [v[1:]] if n_nonlinear else []
    if A.shape[0]:
        g.append(ca.mtimes(ca.DM(A), z))
    gg = ca.vertcat(*g) if g else ca.MX(0, 1)
    lbg = np.concatenate(([-np.inf] * n_nonlinear, lo)) if gg.shape[0] else np.zeros(0)
    ubg = np.concatenate(([0.0] * n_nonlinear, hi)) if gg.shape[0] else np.zeros(0)
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": int(max_iter),
            "ipopt.hessian_approximation": "limited-memory", "ipopt.tol": 1e-6, "ipopt.acceptable_tol": 1e-4,
            "ipopt.acceptable_iter": 5, "ipopt.mu_strategy": "adaptive"}
    solver = ca.nlpsol("ed_ipopt", "ipopt", {"x": z, "f": v[0], "g": gg}, opts)
    try:
        sol = solver(x0=z0, lbx=lbz, ubx=ubz, lbg=lbg, ubg=ubg)
    except BaseException as e:
        raise (raised[0] if raised else e) from None
    if raised:
        raise raised[0]
    st = solver.stats()
    if str(st.get("return_status")) == "NonIpopt_Exception_Thrown":
        # not from the callbacks (recorded above): CasADi's own interrupt check saw Ctrl-C or SIGTERM
        raise KeyboardInterrupt("IPOPT interrupted")
    return {"z": np.array(sol["x"]).ravel(), "status": str(st.get("return_status")),
            "iterations": int(st.get("iter_count", 0))}
