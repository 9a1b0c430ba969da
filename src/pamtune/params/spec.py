"""The schema of a pamtune parameter set: every field, its unit, range and the reason for its
default.

A parameter set is a TOML document with the sections below. ``FIELDS`` is the single source of
truth: validation, ``pamtune params show``, the kernel's parameter layout and the docs all read it.
Defaults are those of the thesis's Table 1 system; where the thesis gives no value, the
``reason`` says why pamtune chose the default.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Field:
    """One parameter-set field.

    Attributes
    ----------
    section, name : str
        TOML table and key, e.g. ``"muscle"``, ``"rest_length_m"``.
    default : Any
        Default value (Table 1 where the thesis gives one).
    unit : str
        SI unit, ``"-"`` for dimensionless, ``""`` for text.
    lo, hi : float or None
        Inclusive bounds for numbers (None = unbounded).
    choices : tuple of str or None
        Allowed values for text fields.
    doc : str
        What it is.
    reason : str
        Where the default comes from.
    kernel : bool
        True if the simulator takes it per instance (it can then be an array in a batch).
    """

    section: str
    name: str
    default: Any
    unit: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] | None = None
    doc: str = ""
    reason: str = ""
    kernel: bool = True
    integer: bool = False

    @property
    def key(self) -> str:
        return f"{self.section}.{self.name}"


T1 = "thesis Table 1"
F = Field
FIELDS: list[Field] = [
    # --- muscle (sections 3.2, 6.1)
    F("muscle", "rest_length_m", 0.127, "m", 1e-3, 10.0, doc="rest length l_rest", reason=T1),
    F("muscle", "initial_length_m", 0.127, "m", 1e-3, 10.0, doc="length l0 at the load's initial coordinate", reason=T1),
    F("muscle", "thread_length_m", 0.145, "m", 1e-3, 10.0, doc="unrolled braid-thread length L", reason=T1),
    F("muscle", "turns", 1.6, "-", 0.05, 100.0, doc="turns n of one thread around the muscle", reason=T1),
    F("muscle", "braid_stiffness_n_per_m", 3.0e6, "N/m", 0.0, 1e10,
      doc="braid axial stiffness k_b beyond l_rest (eq 6.1, sign fixed)", reason=T1),
    F("muscle", "damping_n_s_per_m", 100.0, "N s/m", 0.0, 1e5, doc="dashpot c in parallel with the muscle",
      reason="not given (thesis: determined experimentally); 100 N s/m makes the thesis Table 2 gains give the "
             "published kind of response (no sustained oscillation, IAE 1.9e-3 m s vs 1.6e-3 in Table 3); "
             "10 N s/m leaves a large limit cycle. Identify yours with `pamtune fit dynamic`"),
    # --- gas (6.2-6.5)
    F("gas", "temperature_k", 293.15, "K", 1.0, 2000.0, doc="gas temperature T (isothermal)", reason=T1),
    F("gas", "gas_constant_j_per_kg_k", 287.058, "J/(kg K)", 1.0, 1e5, doc="specific gas constant R", reason=T1),
    F("gas", "atmospheric_pressure_pa", 101325.0, "Pa", 1.0, 1e7, doc="atmospheric pressure P_atm", reason=T1),
    F("gas", "initial_pressure_pa", 101325.0, "Pa", 1.0, 1e8, doc="initial absolute muscle pressure P_int0", reason=T1),
    # --- supply
    F("supply", "gauge_pressure_pa", 6.0e5, "Pa", 0.0, 1e8, doc="supply gauge pressure at the fill valve",
      reason="not given; 6 bar gauge is regulated shop air and within the MHJ10's and Festo muscles' ratings"),
    # --- valves (6.2)
    F("valve", "law", "iso6358", "", choices=("iso6358", "empirical"), kernel=False, doc="mass-flow law of both valves",
      reason="ISO 6358 is the standard, well-defined law; 'empirical' is eq 6.6 in pamtune's reading"),
    F("valve", "sonic_conductance_m3_per_s_pa", 4.0e-9, "m^3/(s Pa)", 0.0, 1e-3, doc="ISO 6358 sonic conductance C of each valve",
      reason="not given; ESTIMATE for an MHJ10-class fast valve, 0.4 dm^3/(s bar) (no datasheet value found)"),
    F("valve", "critical_pressure_ratio", 0.38, "-", 0.0, 0.999, doc="ISO 6358 critical pressure ratio b",
      reason="not given; ESTIMATE for an MHJ10-class valve"),
    F("valve", "switching_time_s", 1.0e-3, "s", 0.0, 1.0, doc="first-order opening/closing time constant of the valves",
      reason="not given; ~1 ms is typical of fast solenoid valves (not verified for the MHJ10)"),
    F("valve", "empirical_m_max_kg_per_s", 5.2e-3, "kg/s", 0.0, 10.0, doc="eq 6.6 flow scale m_max",
      reason="not given; chosen so the full-difference flow m_max(1-1/e) equals the ISO default's choked flow at 7 bar abs (3.3 g/s)"),
    F("valve", "empirical_s", 0.5, "-", 1e-3, 10.0, doc="eq 6.6 exponent part s (only s+f is identifiable)",
      reason="not given; s+f = 0.5 mimics the square-root subsonic law"),
    F("valve", "empirical_f", 0.0, "-", 0.0, 10.0, doc="eq 6.6 exponent part f", reason="not given; see empirical_s"),
    # --- PWM (6.3)
    F("pwm", "frequency_hz", 100.0, "Hz", 0.1, 1e5, doc="PWM modulation frequency f_mod of both valves",
      reason="not given; 100 Hz is well within a fast valve's switching rate and gives 100 physics steps "
             "(1 % duty resolution) per period at dt = 1e-4 s"),
    F("pwm", "start_phase", "on", "", choices=("on", "off"), kernel=False,
      doc="phase a PWM burst starts with (at t = 0 and whenever a valve's duty leaves 0): 'on' = the on-time d/f first, "
          "'off' = the off-time (1-d)/f first (a dead time; pamtune before issue 10)",
      reason="edge-aligned PWM peripherals start every period with the on-phase: STM32 timers in PWM mode 1 (RM0090, "
             "'OCxREF is high as long as TIMx_CNT < TIMx_CCRx'), the BeagleBone's eHRPWM as Linux's pwm-tiehrpwm sets it "
             "up (output high at counter zero, low at compare A); a duty written from 0 takes effect at the next period "
             "start, immediately after a counter restart, never after an off-time"),
    # --- load (6.4 and the arm of fig. 30)
    F("load", "type", "mass_spring", "", choices=("mass_spring", "arm"), kernel=False, doc="which load the muscle drives"),
    F("load", "mass_kg", 0.5, "kg", 1e-6, 1e4, doc="mass-spring: the mass m", reason=T1),
    F("load", "gravity_m_per_s2", 9.8, "m/s^2", 0.0, 100.0, doc="mass-spring: gravitational acceleration g", reason=T1),
    F("load", "spring_n_per_m", 300.0, "N/m", 0.0, 1e8, doc="mass-spring: spring constant k", reason=T1),
    F("load", "initial_position_m", 0.0, "m", -1.0, 1.0, doc="mass-spring: initial height z0 (spring at rest at z = 0)", reason=T1),
    F("load", "inertia_kg_m2", 0.05, "kg m^2", 1e-8, 1e3, doc="arm: inertia about the joint",
      reason="thesis gives no arm data; a 0.3 m link with a 0.4 kg hand-side payload: 0.4 * 0.3^2 + link ~ 0.05"),
    F("load", "pulley_radius_m", 0.02, "m", 1e-4, 1.0, doc="arm: moment arm of the muscle cable on the joint",
      reason="chosen: 83 -> 105 deg then needs 7.7 mm of muscle contraction (6 %), mid-range for the Table 1 muscle"),
    F("load", "spring_n_m_per_rad", 1.0, "N m/rad", 0.0, 1e5, doc="arm: torsion return spring",
      reason="chosen: 0.79 N m at 105 deg, i.e. ~39 N of muscle tension, well inside the muscle's range"),
    F("load", "spring_rest_angle_deg", 60.0, "deg", -360.0, 360.0, doc="arm: rest angle of the return spring",
      reason="chosen below the initial angle so the spring preloads the vented muscle's braid"),
    F("load", "joint_damping_n_m_s_per_rad", 1.0, "N m s/rad", 0.0, 1e3, doc="arm: joint viscous friction",
      reason="chosen: with 0.02 (bare bearings) the 30 Hz camera loop with 66 ms of dead time cannot damp the arm "
             "(best random-search IAE 11 deg s with 12-50 % overshoot); 1.0 (a damped joint, as rehabilitation "
             "devices have) allows ~4 % overshoot"),
    F("load", "initial_angle_deg", 83.0, "deg", -360.0, 360.0, doc="arm: initial joint angle (muscle at initial length)",
      reason="the thesis's bench step 83 -> 105 deg (6.8.2.2)"),
    # --- controller (6.5, 6.6)
    F("controller", "kp", 800.0, "1/unit", 0.0, 1e9, doc="proportional gain (duty per metre, or per radian for the arm)",
      reason="near the thesis's SA results (Table 2)"),
    F("controller", "ki", 100.0, "1/(unit s)", 0.0, 1e9, doc="integral gain", reason="near Table 2"),
    F("controller", "kd", 16.0, "s/unit", 0.0, 1e9, doc="derivative gain", reason="near Table 2"),
    F("controller", "derivative_filter_s", 0.0, "s", 0.0, 10.0,
      doc="time constant Tf of the first-order derivative filter, D(s) = kd s / (1 + Tf s) (backward Euler; "
          "python-control's and industrial PID blocks' N = kd/(kp Tf)); 0 = unfiltered (eq 6.12)",
      reason="the thesis's PID (eq 6.12) has no filter; with sensor noise set one (a few controller periods or more)"),
    F("controller", "setpoint_weight", 1.0, "-", 0.0, 1.0,
      doc="set-point weight b of the proportional term, kp (b sp - y); 1 = kp e (eq 6.12)",
      reason="eq 6.12; b < 1 softens the set-point kick without slowing the disturbance response"),
    F("controller", "rate_hz", 0.0, "Hz", 0.0, 1e6, kernel=False, doc="controller sample rate; 0 = every physics step",
      reason="the thesis's simulation ran the PID inside the Euler loop (10 kHz); the bench ran at 30 Hz"),
    F("controller", "output_limit", 1.0, "-", 0.0, 1.0, doc="saturation of the PID output (PWM duty)",
      reason="a duty cycle cannot exceed 1"),
    F("controller", "anti_windup", "clamp", "", choices=("clamp", "none"), kernel=False,
      doc="anti-windup: 'clamp' stops integrating while saturated in the direction of the error",
      reason="conditional integration is the simplest robust scheme; the thesis mentions none"),
    F("controller", "derivative", "error", "", choices=("error", "measurement"), kernel=False,
      doc="derivative on the error (eq 6.12) or on the measurement (no set-point kick)", reason="eq 6.12"),
    F("controller", "correction", "none", "", choices=("none", "exp"), kernel=False,
      doc="eq 6.14 output correction: 'exp' gives u_c = exp(u) - 1 (pamtune's reading), then saturation",
      reason="the thesis's tables do not say whether their gains include it"),
    # --- scenario
    F("scenario", "setpoint", 0.02, "m or deg", -1e3, 1e3, doc="set-point: mass height [m] or arm angle [deg]",
      reason="not given; 20 mm (about half the Table 1 muscle's stroke) reproduces Table 2/3 scales: rise ~0.15 s, IAE ~1.6e-3 m s"),
    F("scenario", "duration_s", 5.0, "s", 1e-4, 3600.0, kernel=False, doc="simulated time t_s", reason="thesis 6.8.2.1: 5 s"),
    F("scenario", "step_time_s", 0.0, "s", 0.0, 3600.0, doc="time of the set-point step (before it the set-point is the initial position)",
      reason="the thesis steps at t = 0"),
    # --- sensor
    F("sensor", "delay_s", 0.0, "s", 0.0, 10.0, kernel=False, doc="measurement dead time (rounded to controller samples)",
      reason="ideal sensor in the thesis's simulation; the camera bench has 50-130 ms"),
    F("sensor", "noise_std", 0.0, "m or deg", 0.0, 1e3, doc="Gaussian measurement noise (load units)", reason="ideal sensor"),
    F("sensor", "quantisation", 0.0, "m or deg", 0.0, 1e3, doc="measurement quantisation step (0 = none)", reason="ideal sensor"),
    F("sensor", "seed", 0, "-", 0, 2**62, kernel=False, integer=True, doc="seed of the sensor-noise generator"),
    # --- numerics (6.7)
    F("simulation", "dt_s", 1.0e-4, "s", 1e-7, 1e-2, kernel=False, doc="integration step", reason="thesis 6.7"),
    F("simulation", "method", "euler", "", choices=("euler", "rk4"), kernel=False,
      doc="'euler': semi-implicit Euler (thesis RK-1 in its stable form); 'rk4': classical Runge-Kutta",
      reason="thesis 6.7; plain explicit Euler is unstable on the braid mode (omega dt = 0.24, growth 3 % per step)"),
]

FIELD_BY_KEY: dict[str, Field] = {f.key: f for f in FIELDS}
SECTIONS: tuple[str, ...] = tuple(dict.fromkeys(f.section for f in FIELDS))
#: Per-instance (batchable) float fields, in kernel layout order.
KERNEL_FIELDS: list[Field] = [f for f in FIELDS if f.kernel]
KERNEL_INDEX: dict[str, int] = {f.key: i for i, f in enumerate(KERNEL_FIELDS)}
