"""MJCF generation of the throw scene: one compiled MuJoCo scene for every basket position.

The template is ``assets/throw.xml``; :class:`ThrowSpec` holds every number that goes into it.
The basket's position (the task) is not in the XML: it is the basket body's ``body_pos``, set
on copies of the one compiled scene (``gpdmp.environments.throw.sim.evaluate``), so a new task
compiles nothing.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import string

import mujoco

from gpdmp import assets

TEMPLATE = assets.path("throw.xml")

# Sensor layout (sensordata columns): ball centre, hand (x, y, z world positions).
BALL = slice(0, 3)
HAND = slice(3, 6)
N_SENSORDATA = 6
# Controls (the rollout's control_spec): commanded hand position x, z, velocity x, z, then the
# grip's activation (1 held, 0 released).
N_CTRL = 4
CONTROL_SPEC = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_EQ_ACTIVE
N_CONTROL = N_CTRL + 1
# State layout (mjSTATE_FULLPHYSICS: time, qpos, qvel; joints hand_x, hand_z, ball_x, ball_z).
STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS
HAND_QPOS, BALL_QPOS = slice(1, 3), slice(3, 5)
HAND_QVEL, BALL_QVEL = slice(5, 7), slice(7, 9)
N_STATE = 9


@dataclasses.dataclass(frozen=True)
class ThrowSpec:
    """Physical parameters of the throw scene (SI units: m, kg, s, N).

    Parameters
    ----------
    half_width : float
        Inner half-width of the basket along x (m).
    depth : float
        Inner depth of the basket, rim plane to floor top (m).
    wall : float
        Wall and floor thickness (m).
    ball_radius, ball_mass : float
        A tennis ball's radius (m) and mass (kg).
    hand_mass : float
        Moving mass of the hand (kg); gravity-compensated, as an arm's controller would.
    density : float
        Air density (kg/m^3) of MuJoCo's inertia-box drag on the ball.
    ground_z : float
        Height of the floor (m) below the hand's start.
    timestep : float
        Simulation step (s) = the DMP's step.
    kp : float
        Position gain of the hand's actuators (N/m).
    kv : float or None
        Velocity gain (N s/m); None = critical damping 2 sqrt(kp m_hand).
    force_limit : float
        Force limit of every actuator (N).
    friction : float
        Sliding friction of the ball's contacts.
    contact_timeconst : float
        Contact solref time constant (s), >= 2 timesteps (critically damped: little bounce,
        as a basket's soft floor).
    grip_timeconst : float
        Time constant of the weld holding the ball (s), >= 2 timesteps.
    """

    half_width: float = 0.10
    depth: float = 0.15
    wall: float = 0.01
    ball_radius: float = 0.033
    ball_mass: float = 0.057
    hand_mass: float = 1.0
    density: float = 1.2
    ground_z: float = -1.0
    timestep: float = 0.002
    kp: float = 20000.0
    kv: float | None = None
    force_limit: float = 200.0
    friction: float = 0.5
    contact_timeconst: float = 0.005
    grip_timeconst: float = 0.004

    def __post_init__(self) -> None:
        if self.half_width <= self.ball_radius:
            raise ValueError(f"basket half-width {self.half_width} m must exceed the ball radius")
        for name in ("depth", "wall", "ball_radius", "ball_mass", "hand_mass", "timestep", "kp",
                     "force_limit"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.density < 0:
            raise ValueError(f"density must not be negative, got {self.density}")

    @property
    def damping_gain(self) -> float:
        """Velocity gain kv actually used (N s/m)."""
        return self.kv if self.kv is not None else 2.0 * math.sqrt(self.kp * self.hand_mass)


def check_basket(distance: float, height: float, spec: ThrowSpec) -> tuple[float, float]:
    """Validate a basket position (m) against what the scene can model; return it as floats.

    Only the physics is checked: finite numbers, the basket in front of the hand (its near wall
    beyond the ball's radius from the start) and its floor above the ground. Which tasks belong
    to the skill is the skill definition's ``limits``, which the service checks.
    """
    values = []
    for name, raw in (("distance", distance), ("height", height)):
        try:
            value = float(raw)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a number, got {raw!r}") from None
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {raw!r}")
        values.append(value)
    d, h = values
    nearest = spec.half_width + spec.wall + spec.ball_radius
    if d <= nearest:
        raise ValueError(f"distance {d} m is too short for the scene to model: the basket's "
                         f"near wall would overlap the hand (distance must exceed {nearest:g} m)")
    if h - spec.depth - spec.wall <= spec.ground_z:
        raise ValueError(f"height {h} m puts the basket's floor below the ground "
                         f"({spec.ground_z:g} m); it must exceed "
                         f"{spec.ground_z + spec.depth + spec.wall:g} m")
    return d, h


def build_mjcf(spec: ThrowSpec) -> str:
    """The MJCF XML text of the scene described by ``spec``."""
    half_wall = spec.wall / 2
    values = {
        "timestep": spec.timestep,
        "density": spec.density,
        "friction": spec.friction,
        "contact_timeconst": spec.contact_timeconst,
        "grip_timeconst": spec.grip_timeconst,
        "ground_z": spec.ground_z,
        "hand_mass": spec.hand_mass,
        "hand_offset": spec.ball_radius + 0.01,
        "ball_radius": spec.ball_radius,
        "ball_mass": spec.ball_mass,
        "half_wall": half_wall,
        "half_depth": spec.depth / 2 + half_wall,
        "floor_z": -spec.depth - half_wall,
        "floor_half_x": spec.half_width + spec.wall,
        "wall_x": spec.half_width + half_wall,
        "wall_z": -spec.depth / 2 - half_wall,
        "kp": spec.kp,
        "kv": spec.damping_gain,
        "force_limit": spec.force_limit,
    }
    return string.Template(TEMPLATE.read_text()).substitute(
        {k: repr(float(v)) for k, v in values.items()})


@functools.lru_cache(maxsize=8)
def load_scene(spec: ThrowSpec) -> mujoco.MjModel:
    """Compile (and cache per spec) the scene; treat the result as read-only (copy it)."""
    mj_model = mujoco.MjModel.from_xml_string(build_mjcf(spec))
    if (mj_model.nsensordata != N_SENSORDATA or mj_model.nu != N_CTRL or mj_model.neq != 1
            or mujoco.mj_stateSize(mj_model, STATE) != N_STATE
            or mujoco.mj_stateSize(mj_model, CONTROL_SPEC) != N_CONTROL):
        raise RuntimeError("assets/throw.xml does not match gpdmp.environments.throw.sim.scene's "
                           "layout")
    return mj_model


BASKET_BODY = "basket"
BALL_BODY = "ball"
