"""Bouc-Wen hysteretic oscillator of the Noel-Schoukens identification benchmark.

``m_L y'' + c_L y' + k_L y + z = u``,
``z' = alpha y' - beta (gamma |y'| |z|^(nu-1) z + delta y' |z|^nu)``
(J.P. Noel and M. Schoukens, "Hysteretic benchmark with a dynamic
nonlinearity", 2016; data in ``data/boucwen_benchmark``).

States ``q = y`` [m], ``qd = y'`` [m/s], ``z`` [N]; input ``u`` [N] (force); output
``y``.  Nominal values are the benchmark's published true values.  ``alpha``,
``beta`` and ``k_L`` span decades and are log-scaled; ``gamma`` and ``delta``
are linear (``delta`` is negative).  ``nu`` is kept at 1 by default
(``fix_nu``), as in the benchmark, where ``|z|^(nu-1)`` with ``nu = 1`` is
non-smooth only at ``z = 0``.
"""
from __future__ import annotations

from idkit.blocks import boucwen_displacement_rate
from idkit.model import Model, ModelBuilder

__all__ = ["build"]


def build(**opts: object) -> Model:
    """Build the Bouc-Wen benchmark oscillator (no options; nominal = published truth).

    Returns
    -------
    Model
        States ``q, qd, z``; input ``u``; output ``y``; parameters
        ``m_L, c_L, k_L, alpha, beta, gamma, delta, nu``.
    """
    if opts:
        from idkit.errors import DesignError

        raise DesignError(f"boucwen_oscillator takes no options, got {sorted(opts)}")
    b = ModelBuilder("boucwen_oscillator", description=__doc__ or "")
    q = b.state("q", unit="m", description="displacement y")
    qd = b.state("qd", unit="m/s", description="velocity y'")
    z = b.state("z", unit="N", description="Bouc-Wen restoring force")
    u = b.input("u", unit="N", description="input force")
    mL = b.parameter("m_L", 2.0, lower=0.1, upper=50.0, unit="kg", scale="log", description="mass")
    cL = b.parameter("c_L", 10.0, lower=0.01, upper=1e3, unit="N s/m", scale="log", description="viscous damping")
    kL = b.parameter("k_L", 5e4, lower=1e2, upper=1e7, unit="N/m", scale="log", description="linear stiffness")
    alpha = b.parameter("alpha", 5e4, lower=1e2, upper=1e7, unit="N/m", scale="log",
                        description="Bouc-Wen stiffness")
    beta = b.parameter("beta", 1e3, lower=1.0, upper=1e6, unit="1/m", scale="log", description="Bouc-Wen scale")
    gamma = b.parameter("gamma", 0.8, lower=-5.0, upper=5.0, unit="-", description="Bouc-Wen shape")
    delta = b.parameter("delta", -1.1, lower=-5.0, upper=5.0, unit="-", description="Bouc-Wen shape")
    nu = b.parameter("nu", 1.0, lower=1.0, upper=4.0, unit="-", description="Bouc-Wen smoothness exponent")
    b.ode("q", qd)
    b.ode("qd", (u - cL * qd - kL * q - z) / mL)
    b.ode("z", boucwen_displacement_rate(z, qd, alpha, beta, gamma, delta, nu))
    b.output("y", q, unit="m", description="measured displacement")
    return b.build()
