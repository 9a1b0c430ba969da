"""A plant defined outside pamtune: a single-acting pneumatic cylinder with a return spring, its
chamber pressure set by a proportional valve with a first-order lag.

Nothing inside ``src/`` is touched to add it: declare the fields, the states, one ``derive`` and
the right-hand side, and the compiled harness supplies the integrator, PID, sensor, scenario,
metrics and recording. ``run.py`` simulates a batch, reads the metrics and tunes it.
"""
from pamtune.plants import Field, Plant, replace_field


def derive(v, dt):
    """Derived per-instance quantities (NumPy arrays, one entry per instance)."""
    return {"area_m2": 3.141592653589793 * v["cylinder_bore_m"] ** 2 / 4.0}


def rhs(x, v, p, u, area_m2, cylinder_p_max_pa, cylinder_tau_s, load_mass_kg, load_spring_n_per_m,
        load_damping_n_s_per_m):
    """(dx, dv, dp, force [N]): argument names are states, the controller output ``u``, fields
    (``section_name``) and derived names; the harness binds them at compile time."""
    command = min(max(u, 0.0), 1.0) * cylinder_p_max_pa
    force = p * area_m2 - load_spring_n_per_m * x - load_damping_n_s_per_m * v
    return v, force / load_mass_kg, (command - p) / cylinder_tau_s, force


def measure(x):
    return x


def valid(x, cylinder_stroke_m):
    return (x > -1e-3) & (x < cylinder_stroke_m)


PLANT = Plant(
    name="cylinder",
    description="single-acting cylinder, proportional valve with a first-order lag, spring return",
    fields=(
        Field("cylinder", "bore_m", 0.02, "m", 1e-3, 1.0, doc="piston diameter", reason="a 20 mm cylinder"),
        Field("cylinder", "stroke_m", 0.1, "m", 1e-3, 10.0, doc="usable stroke", reason="100 mm"),
        Field("cylinder", "p_max_pa", 6e5, "Pa", 0.0, 1e7, doc="valve output at u = 1 (gauge)", reason="6 bar"),
        Field("cylinder", "tau_s", 0.03, "s", 1e-4, 10.0, doc="valve + chamber time constant", reason="a fast valve"),
        Field("load", "mass_kg", 1.0, "kg", 1e-3, 1e3, doc="moving mass"),
        Field("load", "spring_n_per_m", 2000.0, "N/m", 0.0, 1e6, doc="return spring"),
        Field("load", "damping_n_s_per_m", 40.0, "N s/m", 0.0, 1e5, doc="viscous friction"),
        replace_field("controller.kp", default=20.0), replace_field("controller.ki", default=60.0),
        replace_field("controller.kd", default=0.2), replace_field("scenario.setpoint", default=0.05, unit="m"),
        replace_field("scenario.duration_s", default=1.0),
    ),
    states=("x", "v", "p"),
    kinematics={"x": "v"},
    outputs=("force_n",),
    derived=("area_m2",),
    derive=derive, rhs=rhs, measure=measure, valid=valid,
    peak=("force_n", "max_force_n"),
)
