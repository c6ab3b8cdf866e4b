"""A brushed DC motor with viscous and Coulomb friction: a plant file for idkit.

    L di/dt  = V - R i - K omega
    J dw/dt  = K i - b omega - Tc tanh(omega / w_s)

States: armature current i [A], shaft speed omega [rad/s]; input: voltage V [V];
outputs: the measured current and speed.  The Coulomb friction torque Tc sign(omega)
is smoothed with tanh over w_s (``friction_width``, a build option) so the
model is differentiable; w_s is a modelling choice, not identified.

Use it with any idkit command:  idkit describe dc_motor.py
                                idkit identify --model dc_motor.py --data log.csv ...
"""
from idkit import ModelBuilder
from idkit.blocks import smooth_sign


def build(friction_width: float = 0.1):
    """Build the motor model; ``friction_width`` is w_s [rad/s] of the smoothed Coulomb friction."""
    b = ModelBuilder("dc_motor", description=__doc__)
    i = b.state("i", unit="A", description="armature current")
    w = b.state("omega", unit="rad/s", description="shaft speed")
    V = b.input("V", unit="V", description="armature voltage")
    R = b.parameter("R", 2.0, lower=0.1, upper=20.0, unit="ohm", description="armature resistance")
    L = b.parameter("L", 0.05, lower=1e-4, upper=1.0, unit="H", scale="log", description="armature inductance")
    K = b.parameter("K", 0.1, lower=0.01, upper=1.0, unit="N m/A", description="torque and back-emf constant")
    J = b.parameter("J", 1e-3, lower=1e-5, upper=0.1, unit="kg m^2", scale="log", description="rotor inertia")
    bv = b.parameter("b", 5e-4, lower=0.0, upper=0.05, unit="N m s/rad", description="viscous friction")
    Tc = b.parameter("Tc", 0.02, lower=0.0, upper=0.5, unit="N m", description="Coulomb friction torque")
    b.ode("i", (V - R * i - K * w) / L)
    b.ode("omega", (K * i - bv * w - Tc * smooth_sign(w, friction_width)) / J)
    b.output("current", i, unit="A")
    b.output("speed", w, unit="rad/s")
    return b.build()
