"""Controller parameters: the law, its rate and a gain set from config/controller.yaml.

Who owns a value (README "Configuration"): what defines a study is required in the
controller file and has no default in code: the law, the gain set chosen and every gain
of each set (its `ssmc_tde` and CTC gains too), the direction mode, and the graph's rate
(`rate_hz` under `/**`, read by dualarm_msgs_util.config.control_rate_hz and handed in
here). The tunables of mechanisms have their one default in a typed schema: the
direction estimator's in DirectionConfig, the re-entry's in ReentryConfig, the Nussbaum
limit in nussbaum.ZETA_LIMIT; a controller file lists only the ones it changes.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dualarm_msgs_util.config import (
    DEFAULT_CONTROLLER_FILE,
    MAX_RATE_HZ,
    MIN_RATE_HZ,
    RATE_PARAMETER,
    ConfigError,
    Fields,
    check_number,
    control_rate_hz,
    node_parameters,
    per_joint,
    resolve_path,
)

from .direction.config import DIRECTION_MODES, DirectionConfig
from .nussbaum import MAX_ZETA_LIMIT, ZETA_LIMIT
from .reentry import ReentryConfig

#: The fields of a gain set's `ssmc_tde` section (config/controller.yaml explains them):
#: the reaching gain k (1/s, inside M), the switching gain eta (N*m) and its boundary
#: layer phi (rad/s); all three required.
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
    #: |zeta| beyond which the Nussbaum gain is declared overflowed (nussbaum.ZETA_LIMIT).
    zeta_limit: float
    direction: DirectionConfig
    #: The `ssmc_tde` section of the gain set.
    tde: TdeGains


@dataclass(frozen=True)
class ControllerConfig:
    law: str
    rate_hz: float
    gain_set: str
    gains: Gains
    source: str
    #: How the controller node takes the arms up again after a pause (controller.py).
    reentry: ReentryConfig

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
    """Read the `controller` node's parameters and the `/**` rate of a controller file;
    the keyword arguments override the file.

    Raises:
        ConfigError: naming the file and the field missing or wrong (the rate too).
    """
    path = resolve_path(path or DEFAULT_CONTROLLER_FILE)
    rate_hz = control_rate_hz(path)
    params = {k: v for k, v in controller_tree(path).items() if k != RATE_PARAMETER}
    if direction_mode:
        params["direction_mode"] = direction_mode
    return controller_config_from_parameters(params, str(path), n_arms, n_joints, rate_hz,
                                             gain_set, law)


def controller_tree(path: Path) -> dict:
    """The `controller` node's parameters in a controller file (its `/**` merged in)."""
    return node_parameters(path, CONTROLLER_NODE)


def controller_config_from_parameters(
    params: dict,
    source: str,
    n_arms: int,
    n_joints: int,
    rate_hz: float,
    gain_set: str | None = None,
    law: str | None = None,
) -> ControllerConfig:
    """The controller configuration of the `controller` node's parameters at the graph's
    rate ``rate_hz`` (the `/**` rate_hz, which the caller has read: a controller file's
    loader or the node's own parameter); ``gain_set`` and ``law`` override the file's.

    Raises:
        ConfigError: naming ``source`` and the field missing or wrong.
    """
    f = Fields(params, source)
    law_name = law or f.string("law")
    rate = check_number(rate_hz, source, RATE_PARAMETER, low=MIN_RATE_HZ, high=MAX_RATE_HZ)
    set_name = gain_set or f.string("gain_set")
    sets = f.sub("gains", required=True)
    if not sets.has(set_name):
        raise ConfigError(source, f"gains.{set_name}",
                          f"no such gain set (sets: {', '.join(sets.keys()) or 'none'})")
    g = sets.sub(set_name)

    def vec(key: str, positive: bool = True) -> np.ndarray:
        values = g.numbers(key, strictly_positive=positive)
        return np.array(per_joint(values, n_arms, n_joints, source, g.field(key)))

    gains = Gains(
        alpha=vec("alpha"),
        sigma=vec("sigma"),
        lam=vec("lambda"),
        k=vec("k"),
        eta=vec("eta", positive=False),
        omega0_rad_s=g.number("omega0_rad_s", strictly_positive=True),
        ctc_kp=vec("ctc_kp"),
        ctc_kd=vec("ctc_kd"),
        zeta_limit=f.number("nussbaum_zeta_limit", ZETA_LIMIT, strictly_positive=True,
                            high=MAX_ZETA_LIMIT),
        direction=direction_config(f),
        tde=tde_gains(g, n_arms, n_joints),
    )
    return ControllerConfig(law_name, rate, set_name, gains, source, reentry_config(f))


def tde_gains(g: Fields, n_arms: int, n_joints: int) -> TdeGains:
    """The `ssmc_tde` section of a gain set, required with all of TDE_FIELDS: k (1/s) and
    phi (rad/s) > 0, eta (N*m) >= 0, each 1, n or K * n values."""
    t = g.sub("ssmc_tde", required=True)
    for key in t.keys():
        if key not in TDE_FIELDS:
            raise t.error(key, f"unknown field (expected one of {', '.join(TDE_FIELDS)})")

    def vec(key: str, positive: bool) -> np.ndarray:
        values = t.numbers(key, strictly_positive=positive, low=0.0)
        return np.array(per_joint(values, n_arms, n_joints, t.source, t.field(key)))

    return TdeGains(k_s=vec("k", True), eta_nm=vec("eta", False), phi_rad_s=vec("phi", True))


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
    """`direction_mode` (required) and the `direction` block of the controller parameters;
    every numeric field of DirectionConfig may be set there and must be > 0, a missing one
    takes its default there."""
    mode = f.string("direction_mode")
    if mode not in DIRECTION_MODES:
        raise f.error("direction_mode", f"must be one of {', '.join(DIRECTION_MODES)}, "
                                        f"got {mode!r}")
    d = f.sub("direction")
    defaults = DirectionConfig(mode=mode)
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
