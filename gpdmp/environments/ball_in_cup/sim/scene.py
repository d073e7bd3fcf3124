"""MJCF generation for the ball-in-a-cup simulation: one MuJoCo scene per string length.

A *scene* is the compiled MuJoCo model (``mujoco.MjModel``, here ``mj_model``) of one cup and
string; "model" alone means the global model of the service (docs/glossary.md).

The template is ``assets/ball_in_cup.xml``; :class:`CupSpec` holds every number that goes into
it. Geometry and gains follow ``shared/notes/simulation.md`` (measured on a prototype) and were
re-checked in ``tests/worker/test_scene.py``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import string

import mujoco

from gpdmp import assets

TEMPLATE = assets.path("ball_in_cup.xml")

# Sensor layout of the generated scene (sensordata columns).
BALL = slice(0, 3)
RIM = slice(3, 6)
STRING = 6
N_SENSORDATA = 7
# Actuator layout (ctrl columns): DMP position y, z then DMP velocity y, z.
N_CTRL = 4
# State layout (mjSTATE_FULLPHYSICS: time, qpos, qvel; joints cup_y, cup_z, ball_y, ball_z).
STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS
CUP_QPOS, BALL_QPOS = slice(1, 3), slice(3, 5)
CUP_QVEL, BALL_QVEL = slice(5, 7), slice(7, 9)
N_STATE = 9


@dataclasses.dataclass(frozen=True)
class CupSpec:
    """Physical parameters of the ball-in-a-cup scene (SI units: m, kg, s, N).

    Parameters
    ----------
    length : float
        String length l (m): anchor-to-ball-centre distance when the string is taut.
    half_width : float
        Inner half-width of the cup along y (m).
    depth : float
        Inner depth of the cup, rim plane to floor top (m).
    wall : float
        Wall and floor thickness (m); thick walls stop the ball sinking through on landing.
    ball_radius, ball_mass : float
        Ball radius (m) and mass (kg).
    cup_mass : float
        Cup mass (kg); gravity-compensated, as a robot arm holding a cup would be.
    timestep : float
        Simulation step (s); equals the DMP integration step so one DMP step is one sim step.
    kp : float
        Position actuator gain (N/m).
    kv : float or None
        Velocity actuator gain (N s/m); None = critical damping 2 sqrt(kp m_cup).
    force_limit : float
        Force limit of every actuator (N).
    friction : float
        Sliding friction of the ball-cup contact.
    contact_timeconst : float
        Contact solref time constant (s), >= 2 timesteps for stability.
    string_timeconst : float
        Time constant of the tendon limit (s): how stiff the inextensible string is; MuJoCo
        clamps it to >= 2 timesteps.
    string_impedance : float
        Constraint impedance (solimp d0 = d_width) of the tendon limit, in (0, 1): closer to
        1 = less give when the string snaps taut.
    """

    length: float
    half_width: float = 0.045
    depth: float = 0.08
    wall: float = 0.01
    ball_radius: float = 0.02
    ball_mass: float = 0.02
    cup_mass: float = 0.3
    timestep: float = 0.002
    kp: float = 10000.0
    kv: float | None = None
    force_limit: float = 60.0
    friction: float = 0.3
    contact_timeconst: float = 0.005
    string_timeconst: float = 0.004
    string_impedance: float = 0.9

    def __post_init__(self) -> None:
        check_length(self.length, self.ball_radius)
        if self.half_width <= self.ball_radius:
            raise ValueError(f"cup half-width {self.half_width} m must exceed the ball radius")
        for name in ("depth", "wall", "ball_radius", "ball_mass", "cup_mass", "timestep", "kp",
                     "force_limit"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")

    @property
    def damping_gain(self) -> float:
        """Velocity gain kv actually used (N s/m)."""
        return self.kv if self.kv is not None else 2.0 * math.sqrt(self.kp * self.cup_mass)

    @property
    def anchor_z(self) -> float:
        """Height of the string anchor relative to the rim (m): under the cup floor."""
        return -(self.depth + self.wall)

    @property
    def rest_ball_z(self) -> float:
        """Height of the resting ball centre relative to the rim (m)."""
        return self.anchor_z - self.length

    def with_length(self, length: float) -> CupSpec:
        """The same cup with another string length."""
        return dataclasses.replace(self, length=float(length))


def check_length(length: float, shortest: float = 0.0) -> float:
    """Validate a string length (m) against what the scene can model; return it as float.

    Only the physics is checked: a finite number above ``shortest`` (the ball's radius: a
    shorter string would hang the ball inside the cup's floor, where it is anchored). Which
    lengths belong to the skill is the skill definition's ``limits``, which the service checks.
    """
    try:
        value = float(length)
    except (TypeError, ValueError):
        raise ValueError(f"string length must be a number, got {length!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"string length must be positive and finite, got {length!r}")
    if value <= shortest:
        raise ValueError(f"string length {value} m is too short for the scene to model: it "
                         f"must exceed {shortest:g} m (the ball would start inside the cup's "
                         f"floor)")
    return value


def build_mjcf(spec: CupSpec) -> str:
    """Return the MJCF XML text of the scene described by ``spec``."""
    half_wall = spec.wall / 2
    values = {
        "timestep": spec.timestep,
        "friction": spec.friction,
        "contact_timeconst": spec.contact_timeconst,
        "string_timeconst": spec.string_timeconst,
        "string_impedance": spec.string_impedance,
        "cup_mass": spec.cup_mass,
        "cup_com_z": -spec.depth / 2,
        "half_width": spec.half_width,
        "half_wall": half_wall,
        "half_depth": spec.depth / 2,
        "floor_z": -spec.depth - half_wall,
        "floor_half_y": spec.half_width + spec.wall,
        "wall_y": spec.half_width + half_wall,
        "wall_z": -spec.depth / 2,
        "anchor_z": spec.anchor_z,
        "ball_z": spec.rest_ball_z,
        "ball_radius": spec.ball_radius,
        "ball_mass": spec.ball_mass,
        "length": spec.length,
        "kp": spec.kp,
        "kv": spec.damping_gain,
        "force_limit": spec.force_limit,
    }
    text = TEMPLATE.read_text()
    return string.Template(text).substitute({k: repr(float(v)) for k, v in values.items()})


@functools.lru_cache(maxsize=64)
def load_scene(spec: CupSpec) -> mujoco.MjModel:
    """Compile (and cache per spec) the scene; treat the result as read-only."""
    mj_model = mujoco.MjModel.from_xml_string(build_mjcf(spec))
    if (mj_model.nsensordata != N_SENSORDATA or mj_model.nu != N_CTRL
            or mujoco.mj_stateSize(mj_model, STATE) != N_STATE):
        raise RuntimeError("assets/ball_in_cup.xml does not match worker.sim.scene's layout")
    return mj_model
