"""Build one Pinocchio model holding K arms from URDF files and the dual-arm description.

All arms live in a single model (separate subtrees of `universe`): arms are not
coupled mechanically, so the mass matrix is block diagonal, and one ABA call per
stage serves every arm. Joint names get the arm's prefix (`arm1_joint1`), vectors
are stacked arm1-then-arm2 in each arm's kinematic order.
"""

from __future__ import annotations

import math
import os
import tempfile
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from dualarm_msgs_util.config import (
    DEFAULT_DESCRIPTION_FILE,
    ConfigError,
    Fields,
    node_parameters,
    resolve_path,
)

from .datasheet import SensorConfig, sensors_from_fields

#: The parameter tree every node reads the description from (`description.*`).
DESCRIPTION_TREE = "description"
COUPLINGS = ("complete", "chain", "ring")
EXAMPLE_ROBOT_DATA = "example-robot-data:"
#: description.joint_limits policies: URDF position limits act as inelastic stops, or not;
#: URDF velocity limits are enforced by the drive (clamp), or not.
POSITION_LIMIT_POLICIES = ("stop", "ignore")
VELOCITY_LIMIT_POLICIES = ("clamp", "ignore")
#: Smallest eigenvalue (kg*m^2) the joint-space mass matrix may have: a gram at a millimetre.
#: Below it a 100 N*m drive would accelerate a joint by 1e11 rad/s^2 (a massless chain).
MIN_MASS_EIGENVALUE_KGM2 = 1e-9
#: Random configurations (besides the neutral one) at which the mass matrix is checked.
MASS_CHECK_SAMPLES = 8
#: Seed of those configurations: the check is deterministic.
MASS_CHECK_SEED = 11
#: URDF joint types a drive moves, and the unit of their effort limit.
EFFORT_UNITS = {"revolute": "N·m", "continuous": "N·m", "prismatic": "N"}
#: A URDF <inertia>'s attributes: the rotational inertia about the COM (kg·m²).
INERTIA_ATTRIBUTES = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def locate_urdf(value: str, base: Path | None) -> Path:
    """A URDF path from the description; `example-robot-data:robots/...` finds the file
    that the example-robot-data wheel installed."""
    if value.startswith(EXAMPLE_ROBOT_DATA):
        # Imported here: importlib.metadata costs every node process 3 MB of RSS.
        import importlib.metadata

        relative = value[len(EXAMPLE_ROBOT_DATA):].lstrip("/")
        try:
            files = importlib.metadata.files("example-robot-data") or []
        except importlib.metadata.PackageNotFoundError:
            files = []
        for f in files:
            if str(f).endswith("example-robot-data/" + relative):
                return Path(str(f.locate()))
        return Path(relative)
    return resolve_path(value, base)


@dataclass(frozen=True)
class ArmSpec:
    """One arm of the description: where it comes from and where it stands (world frame).
    Every field comes from the description file (required there: the robot defines the
    study, so no default here)."""

    name: str
    urdf_path: Path
    joint_prefix: str
    base_xyz_m: tuple[float, float, float]
    base_rpy_rad: tuple[float, float, float]
    tool_frame: str
    rotor_inertia_kgm2: float
    plant_mass_scale: float


@dataclass(frozen=True)
class Description:
    """The robot as both plant and controller see it (the plant adds mass scaling); every
    field from the description file, required there."""

    arms: tuple[ArmSpec, ...]
    coupling: str
    gravity_m_s2: tuple[float, float, float]
    source: str
    position_limits: str
    velocity_limits: str
    #: The `sensors` block (sensors.py); None (no block): the exact state, without delay.
    sensors: SensorConfig | None

    @property
    def arm_names(self) -> list[str]:
        return [a.name for a in self.arms]


def load_description(path: str | os.PathLike[str] | None = None) -> Description:
    """Read the `description` parameters of a ROS 2 parameter file (default config/dualarm.yaml)."""
    path = resolve_path(path or DEFAULT_DESCRIPTION_FILE)
    return description_from_parameters(description_tree(path), str(path))


def description_tree(path: Path) -> object:
    """The `description.*` tree of a parameter file (under `/**`: every node reads it)."""
    return node_parameters(path, "simulator").get(DESCRIPTION_TREE)


def description_from_parameters(data: object, source: str) -> Description:
    f = Fields(data, source, DESCRIPTION_TREE)
    names = f.strings("arm_names")
    if len(set(names)) != len(names):
        raise f.error("arm_names", "arm names must be unique")
    coupling = f.string("coupling")
    if coupling not in COUPLINGS:
        raise f.error("coupling", f"must be one of {', '.join(COUPLINGS)}, got {coupling!r}")
    gravity = tuple(f.numbers("gravity_m_s2", length=3))
    limits = f.sub("joint_limits", required=True)
    for key in limits.keys():
        if key not in ("position", "velocity"):
            raise limits.error(key, "unknown field (expected position, velocity)")
    position = limits.string("position")
    if position not in POSITION_LIMIT_POLICIES:
        raise limits.error("position", f"must be one of {', '.join(POSITION_LIMIT_POLICIES)}, "
                                       f"got {position!r}")
    velocity = limits.string("velocity")
    if velocity not in VELOCITY_LIMIT_POLICIES:
        raise limits.error("velocity", f"must be one of {', '.join(VELOCITY_LIMIT_POLICIES)}, "
                                       f"got {velocity!r}")
    base = Path(source).resolve().parent.parent if Path(source).is_file() else None
    arms = []
    for name in names:
        a = f.sub(name, required=True)
        urdf = locate_urdf(a.string("urdf"), base)
        if not urdf.is_file():
            raise a.error("urdf", f"file not found: {urdf}")
        arms.append(
            ArmSpec(
                name=name,
                urdf_path=urdf,
                joint_prefix=_joint_prefix(a),
                base_xyz_m=tuple(a.numbers("base_xyz_m", length=3)),
                base_rpy_rad=tuple(a.numbers("base_rpy_rad", length=3)),
                tool_frame=a.string("tool_frame"),
                rotor_inertia_kgm2=a.number("rotor_inertia_kgm2", low=0.0),
                plant_mass_scale=a.number("plant_mass_scale", strictly_positive=True),
            )
        )
    prefixes = [a.joint_prefix for a in arms]
    if len(set(prefixes)) != len(prefixes):
        raise f.error("joint_prefix", "every arm needs its own joint_prefix")
    sensors = sensors_from_fields(f.sub("sensors")) if f.has("sensors") else None
    return Description(tuple(arms), coupling, gravity, source, position, velocity, sensors)


def _joint_prefix(a: Fields) -> str:
    """An arm's `joint_prefix`: required, a string ("" names the URDF's joints as they are)."""
    if not a.has("joint_prefix"):
        raise a.error("joint_prefix", "missing")
    value = a.raw("joint_prefix")
    if value is None:  # `joint_prefix:` with nothing after it, as YAML reads it
        return ""
    if not isinstance(value, str):
        raise a.error("joint_prefix", f"expected a string, got {value!r}")
    return value


@dataclass
class MultiArmModel:
    """A Pinocchio model of K arms plus the bookkeeping that maps names to indices."""

    model: pin.Model
    description: Description
    joint_names: list[str]
    arm_joint_names: list[list[str]]
    tool_frame_ids: list[int]
    effort_limit_nm: np.ndarray
    arm_joint_ids: list[list[int]] = field(repr=False)
    nominal_inertias: list[pin.Inertia] = field(repr=False)
    #: The URDF's joint ranges (rad) and speed limits (rad/s); +-inf where a URDF gives none.
    position_lower_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    position_upper_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    velocity_limit_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def n_arms(self) -> int:
        return len(self.arm_joint_names)

    @property
    def n_joints(self) -> int:
        """Joints per arm (all arms have the same count)."""
        return len(self.arm_joint_names[0])

    @property
    def nv(self) -> int:
        return self.model.nv

    def set_mass_scales(self, scales: list[float] | np.ndarray) -> None:
        """Scale each arm's link masses and rotational inertias (COMs unchanged)."""
        for arm, scale in enumerate(scales):
            for jid in self.arm_joint_ids[arm]:
                nominal = self.nominal_inertias[jid]
                self.model.inertias[jid] = pin.Inertia(
                    nominal.mass * float(scale), nominal.lever, nominal.inertia * float(scale)
                )


def _parse_urdf(path: Path) -> pin.Model:
    """buildModelFromUrdf, with urdfdom's stderr chatter turned into one ConfigError."""
    with tempfile.TemporaryFile(mode="w+b") as captured:
        saved = os.dup(2)
        os.dup2(captured.fileno(), 2)
        try:
            model = pin.buildModelFromUrdf(str(path))
            error = None
        except (RuntimeError, ValueError) as exc:
            model, error = None, str(exc).strip() or type(exc).__name__
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        captured.seek(0)
        chatter = captured.read().decode(errors="replace")
    if model is None:
        details = [ln.split("Error:", 1)[1].strip() for ln in chatter.splitlines()
                   if "Error:" in ln]
        raise ConfigError(path, "", f"malformed URDF: {details[0] if details else error}")
    return model


def _urdf_number(path: Path, where: str, name: str, text: str | None) -> float:
    """A URDF attribute's number (NaN and inf included: the caller says which it takes)."""
    if text is None:
        raise ConfigError(path, where, f"{name}: no value")
    try:
        return float(text)
    except ValueError:
        raise ConfigError(path, where, f"{name} {text!r} is not a number") from None


#: An inertia's smallest eigenvalue may be this far below zero (relative to its largest
#: entry) and still count as positive semi-definite: rounding in a URDF's decimals.
INERTIA_TOLERANCE = 1e-12


def check_urdf_values(path: Path) -> None:
    """Refuse what Pinocchio takes as it stands but no drive or body can be: an effort
    limit of a moving joint that is not finite and > 0 (0 saturates every command to
    nothing), a link mass that is not finite and >= 0, a rotational inertia that is not
    finite or not positive semi-definite. A point mass (zero inertia) and a link with
    neither mass nor inertia (a frame such as UR5's tool0) are fine: check_mass_matrix
    judges the chain as a whole.

    Read from the XML, link by link: Pinocchio lumps links joined by fixed joints, which
    could hide a negative mass behind a heavier neighbour. Run before Pinocchio parses the
    file (which names no joint for a negative effort); XML that does not parse is left to
    that parse to report.
    """
    try:
        robot = ElementTree.parse(path).getroot()
    except ElementTree.ParseError:
        return
    except OSError as exc:  # there (resolve found it), but not ours to read
        raise ConfigError(path, "", f"cannot read the URDF ({exc.strerror or exc})") from None
    for joint in robot.findall("joint"):
        unit = EFFORT_UNITS.get(joint.get("type", ""))
        limit = joint.find("limit")
        if unit is None or limit is None or limit.get("effort") is None:
            continue
        where = f"joint {joint.get('name')}"
        effort = _urdf_number(path, where, "effort", limit.get("effort"))
        if not (math.isfinite(effort) and effort > 0.0):
            raise ConfigError(path, where, f"effort limit {effort:g} {unit}: must be finite "
                                           "and > 0 (the drive could not move the joint)")
    for link in robot.findall("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        where = f"link {link.get('name')}"
        mass_tag, inertia_tag = inertial.find("mass"), inertial.find("inertia")
        mass = _urdf_number(path, where, "mass", None if mass_tag is None
                            else mass_tag.get("value"))
        if not (math.isfinite(mass) and mass >= 0.0):
            raise ConfigError(path, where, f"mass {mass:g} kg: must be finite and >= 0")
        values = {k: _urdf_number(path, where, k, None if inertia_tag is None
                                  else inertia_tag.get(k, "0")) for k in INERTIA_ATTRIBUTES}
        for k, v in values.items():
            if not math.isfinite(v):
                raise ConfigError(path, where, f"inertia {k} {v:g} kg·m²: must be finite")
        ixx, ixy, ixz, iyy, iyz, izz = (values[k] for k in INERTIA_ATTRIBUTES)
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        # Positive semi-definite: a point mass (mass > 0, zero inertia) is a body too.
        smallest = float(np.linalg.eigvalsh(inertia)[0])
        if smallest < -INERTIA_TOLERANCE * max(1.0, float(np.abs(inertia).max())):
            shown = ", ".join(f"{k} {values[k]:g}" for k in INERTIA_ATTRIBUTES)
            raise ConfigError(path, where, f"inertia ({shown}) kg·m² is not positive "
                                           f"semi-definite (smallest eigenvalue "
                                           f"{smallest:.3g}); mass {mass:g} kg")


def _load_arm(spec: ArmSpec, source: str) -> pin.Model:
    check_urdf_values(spec.urdf_path)
    arm = _parse_urdf(spec.urdf_path)
    if arm.njoints <= 1:
        raise ConfigError(spec.urdf_path, "", "URDF has no movable joint")
    if arm.nq != arm.nv:
        raise ConfigError(
            spec.urdf_path, "", "only revolute and prismatic joints are supported (nq != nv)"
        )
    if not arm.existFrame(spec.tool_frame):
        raise ConfigError(source, f"description.{spec.name}.tool_frame",
                          f"frame '{spec.tool_frame}' not in {spec.urdf_path.name}")
    for i in range(1, arm.njoints):
        arm.names[i] = spec.joint_prefix + arm.names[i]
    for frame in arm.frames:
        frame.name = spec.joint_prefix + frame.name
    return arm


def _urdf_limits(model: pin.Model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lower, upper, speed) of every joint; a missing or non-finite bound is +-inf, and a
    speed limit of 0 (URDFs write it for "not given") is none."""
    lower = np.array(model.lowerPositionLimit, dtype=float)
    upper = np.array(model.upperPositionLimit, dtype=float)
    speed = np.array(model.velocityLimit, dtype=float)
    lower[~np.isfinite(lower)] = -np.inf
    upper[~np.isfinite(upper)] = np.inf
    speed[~(np.isfinite(speed) & (speed > 0.0))] = np.inf
    return lower, upper, speed


def check_mass_matrix(arms: MultiArmModel) -> None:
    """Refuse a model whose mass matrix is not positive definite (massless links without
    rotor inertia): at the neutral configuration and a few random ones within the joint
    ranges. A singular M would otherwise surface as a 'diverged' control law."""
    model, data = arms.model, arms.model.createData()
    rng = np.random.default_rng(MASS_CHECK_SEED)
    lower = np.maximum(arms.position_lower_rad, -np.pi)
    upper = np.minimum(arms.position_upper_rad, np.pi)
    configurations = [pin.neutral(model)] + [rng.uniform(lower, upper)
                                             for _ in range(MASS_CHECK_SAMPLES)]
    for q in configurations:
        m = pin.crba(model, data, q)
        m = np.triu(m) + np.triu(m, 1).T
        for arm, ids in enumerate(arms.arm_joint_ids):
            idx = [model.joints[j].idx_v for j in ids]
            block = m[np.ix_(idx, idx)]
            if float(np.linalg.eigvalsh(block)[0]) > MIN_MASS_EIGENVALUE_KGM2:
                continue
            spec = arms.description.arms[arm]
            weak = [k for k, i in enumerate(idx) if m[i, i] <= MIN_MASS_EIGENVALUE_KGM2]
            joints = [arms.arm_joint_names[arm][k] for k in weak] or arms.arm_joint_names[arm]
            links = [f.name[len(spec.joint_prefix):] for f in model.frames
                     if f.type == pin.FrameType.BODY and f.parentJoint in
                     [ids[k] for k in weak]]
            raise ConfigError(
                arms.description.source, f"description.{spec.name}",
                f"the mass matrix of {spec.name} is not positive definite at q = "
                f"{np.round(q[idx], 3).tolist()} rad: joints {', '.join(joints)} move no mass"
                + (f" (links {', '.join(links)} of {spec.urdf_path.name} are massless)"
                   if links else "")
                + "; give those links mass and inertia in the URDF or set "
                  f"description.{spec.name}.rotor_inertia_kgm2 > 0")


def build_model(description: Description, plant: bool = False) -> MultiArmModel:
    """The combined model: nominal (the controller's) or, with `plant=True`, mass-scaled."""
    combined = pin.Model()
    arm_joint_names: list[list[str]] = []
    arm_joint_ids: list[list[int]] = []
    tool_ids: list[int] = []
    rotor = []
    for spec in description.arms:
        arm = _load_arm(spec, description.source)
        placement = pin.SE3(pin.rpy.rpyToMatrix(np.array(spec.base_rpy_rad)),
                            np.array(spec.base_xyz_m))
        first = combined.njoints
        combined = pin.appendModel(combined, arm, 0, placement)
        ids = list(range(first, combined.njoints))
        arm_joint_ids.append(ids)
        arm_joint_names.append([combined.names[j] for j in ids])
        rotor += [spec.rotor_inertia_kgm2] * len(ids)
    counts = {len(n) for n in arm_joint_names}
    if len(counts) != 1:
        raise ConfigError(description.source, "description.arm_names",
                          "all arms must have the same number of joints")
    for spec in description.arms:
        tool_ids.append(combined.getFrameId(spec.joint_prefix + spec.tool_frame))
    combined.armature = np.array(rotor, dtype=float)
    combined.gravity = pin.Motion(np.array(description.gravity_m_s2), np.zeros(3))
    names = [n for arm in arm_joint_names for n in arm]
    # Stacked order is the model's velocity order: check rather than assume.
    idx_v = [combined.joints[combined.getJointId(n)].idx_v for n in names]
    if idx_v != list(range(combined.nv)):
        raise ConfigError(description.source, "description", "unexpected joint ordering")
    result = MultiArmModel(
        model=combined,
        description=description,
        joint_names=names,
        arm_joint_names=arm_joint_names,
        tool_frame_ids=tool_ids,
        effort_limit_nm=np.array(combined.effortLimit, dtype=float),
        arm_joint_ids=arm_joint_ids,
        nominal_inertias=[pin.Inertia(i) for i in combined.inertias],
    )
    lower, upper, speed = _urdf_limits(combined)
    bad = [n for n, lo, hi in zip(names, lower, upper, strict=True) if lo > hi]
    if bad:
        raise ConfigError(description.source, "description",
                          f"joints {', '.join(bad)}: URDF lower position limit above the upper")
    result.position_lower_rad, result.position_upper_rad = lower, upper
    result.velocity_limit_rad_s = speed
    if description.sensors is not None:
        description.sensors.for_joints(names)  # a per-joint entry must name a joint
    if plant:
        result.set_mass_scales([a.plant_mass_scale for a in description.arms])
    check_mass_matrix(result)
    return result
