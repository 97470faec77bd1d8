"""Controller parameters: the law, its rate and a gain set from config/controller.yaml."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dualarm_msgs_util.config import (
    DEFAULT_CONTROLLER_FILE,
    ConfigError,
    Fields,
    node_parameters,
    per_joint,
    resolve_path,
)

from .direction import DIRECTION_MODES, DirectionConfig
from .reentry import ReentryConfig

#: Defaults of a gain set's `ssmc_tde` section (config/controller.yaml explains them): the
#: reaching gain (1/s, inside M), the switching gain (N*m) and its boundary layer (rad/s).
DEFAULT_TDE_K_S = 10.0
DEFAULT_TDE_ETA_NM = 0.5
DEFAULT_TDE_PHI_RAD_S = 0.05
TDE_FIELDS = ("k", "eta", "phi")
#: The node whose parameters a controller file holds.
CONTROLLER_NODE = "controller"
#: The controller configuration besides its flat law, gain_set and direction_mode: the
#: gain sets (`gains.<set>.*`, required), the direction estimator's settings and the
#: Nussbaum limit, which the controller node reads once at start-up.
GAINS_TREE = "gains"
CONFIG_TREES = (GAINS_TREE, "direction", "nussbaum_zeta_limit", "reentry")


@dataclass(frozen=True)
class TdeGains:
    """Gains of the SSMC-TDE baseline, per joint (length K * n)."""

    k_s: np.ndarray
    eta_nm: np.ndarray
    phi_rad_s: np.ndarray


@dataclass(frozen=True)
class Gains:
    """Per-joint gains, stacked arm1-then-arm2 (length K * n)."""

    alpha: np.ndarray
    sigma: np.ndarray
    lam: np.ndarray
    k: np.ndarray
    eta: np.ndarray
    omega0_rad_s: float
    ctc_kp: np.ndarray
    ctc_kd: np.ndarray
    zeta_limit: float = 26.0
    direction: DirectionConfig = DirectionConfig()
    #: The `ssmc_tde` section of the gain set; None: the DEFAULT_TDE_* values.
    tde: TdeGains | None = None

    def tde_gains(self) -> TdeGains:
        """The SSMC-TDE gains, the defaults where the gain set has no section."""
        if self.tde is not None:
            return self.tde
        nv = self.lam.size
        return TdeGains(np.full(nv, DEFAULT_TDE_K_S), np.full(nv, DEFAULT_TDE_ETA_NM),
                        np.full(nv, DEFAULT_TDE_PHI_RAD_S))


@dataclass(frozen=True)
class ControllerConfig:
    law: str
    rate_hz: float
    gain_set: str
    gains: Gains
    source: str
    #: How the controller node takes the arms up again after a pause (controller.py).
    reentry: ReentryConfig = ReentryConfig()

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz


def load_controller_config(
    path: str | os.PathLike[str] | None,
    n_arms: int,
    n_joints: int,
    gain_set: str | None = None,
    law: str | None = None,
    direction_mode: str | None = None,
) -> ControllerConfig:
    """Read the `controller` node's parameters; the keyword arguments override the file."""
    path = resolve_path(path or DEFAULT_CONTROLLER_FILE)
    params = controller_tree(path)
    if direction_mode:
        params["direction_mode"] = direction_mode
    return controller_config_from_parameters(params, str(path), n_arms, n_joints, gain_set, law)


def controller_tree(path: Path) -> dict:
    """The `controller` node's parameters in a controller file (its `/**` merged in)."""
    return node_parameters(path, CONTROLLER_NODE)


def controller_config_from_parameters(
    params: dict,
    source: str,
    n_arms: int,
    n_joints: int,
    gain_set: str | None = None,
    law: str | None = None,
) -> ControllerConfig:
    f = Fields(params, source)
    law_name = law or f.string("law", "proposed")
    rate = f.number("rate_hz", 100.0, strictly_positive=True)
    set_name = gain_set or f.string("gain_set", "tuned")
    sets = f.sub("gains", required=True)
    if not sets.has(set_name):
        raise ConfigError(source, f"gains.{set_name}",
                          f"no such gain set (sets: {', '.join(sets.keys()) or 'none'})")
    g = sets.sub(set_name)

    def vec(key: str, default: list[float] | None = None, positive: bool = True) -> np.ndarray:
        values = g.numbers(key, default, strictly_positive=positive)
        return np.array(per_joint(values, n_arms, n_joints, source, g.field(key)))

    gains = Gains(
        alpha=vec("alpha"),
        sigma=vec("sigma"),
        lam=vec("lambda"),
        k=vec("k"),
        eta=vec("eta", positive=False),
        omega0_rad_s=g.number("omega0_rad_s", strictly_positive=True),
        ctc_kp=vec("ctc_kp", [100.0]),
        ctc_kd=vec("ctc_kd", [20.0]),
        zeta_limit=f.number("nussbaum_zeta_limit", 26.0, strictly_positive=True, high=26.6),
        direction=direction_config(f),
        tde=tde_gains(g, n_arms, n_joints) if g.has("ssmc_tde") else None,
    )
    return ControllerConfig(law_name, rate, set_name, gains, source, reentry_config(f))


def tde_gains(g: Fields, n_arms: int, n_joints: int) -> TdeGains:
    """The `ssmc_tde` section of a gain set: k (1/s) and phi (rad/s) > 0, eta (N*m) >= 0,
    each 1, n or K * n values; a missing field takes its default."""
    t = g.sub("ssmc_tde")
    for key in t.keys():
        if key not in TDE_FIELDS:
            raise t.error(key, f"unknown field (expected one of {', '.join(TDE_FIELDS)})")

    def vec(key: str, default: float, positive: bool) -> np.ndarray:
        values = t.numbers(key, [default], strictly_positive=positive, low=0.0)
        return np.array(per_joint(values, n_arms, n_joints, t.source, t.field(key)))

    return TdeGains(k_s=vec("k", DEFAULT_TDE_K_S, True),
                    eta_nm=vec("eta", DEFAULT_TDE_ETA_NM, False),
                    phi_rad_s=vec("phi", DEFAULT_TDE_PHI_RAD_S, True))


def reentry_config(f: Fields) -> ReentryConfig:
    """The `reentry` block of the controller parameters: any numeric field of
    ReentryConfig, > 0; a missing one takes its default."""
    r = f.sub("reentry")
    defaults = ReentryConfig()
    names = list(ReentryConfig.__dataclass_fields__)
    for key in r.keys():
        if key not in names:
            raise r.error(key, f"unknown field (expected one of {', '.join(names)})")
    return ReentryConfig(**{k: r.number(k, getattr(defaults, k), strictly_positive=True)
                            for k in names})


def direction_config(f: Fields) -> DirectionConfig:
    """`direction_mode` and the `direction` block of the controller parameters; every
    numeric field of DirectionConfig may be set there and must be > 0."""
    mode = f.string("direction_mode", DirectionConfig.mode)
    if mode not in DIRECTION_MODES:
        raise f.error("direction_mode", f"must be one of {', '.join(DIRECTION_MODES)}, "
                                        f"got {mode!r}")
    d = f.sub("direction")
    defaults = DirectionConfig()
    names = [k for k in DirectionConfig.__dataclass_fields__ if k != "mode"]
    for key in d.keys():
        if key not in names:
            raise d.error(key, f"unknown field (expected one of {', '.join(names)})")
    values = {k: d.number(k, getattr(defaults, k), strictly_positive=True) for k in names}
    # Checked here, naming the file: the estimator's own check (a ValueError, its
    # contract) came only when a law was built.
    for key, holds in (("min_gain", values["min_gain"] < 1.0),
                       ("max_gain", values["max_gain"] >= 1.0)):
        if not holds:
            raise d.error(key, f"need 0 < min_gain < 1 <= max_gain, got min_gain "
                               f"{values['min_gain']:g}, max_gain {values['max_gain']:g}")
    return DirectionConfig(mode=mode, **values)
