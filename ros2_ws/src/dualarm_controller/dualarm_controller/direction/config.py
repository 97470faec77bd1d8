"""The robust direction estimator's tunables: one default each, documented here."""

from __future__ import annotations

from dataclasses import dataclass

DIRECTION_MODES = ("robust", "paper")


@dataclass(frozen=True)
class DirectionConfig:
    """Parameters of the robust estimator: the `direction` block of the controller
    parameters. The mode is the controller file's `direction_mode` (required there: it
    chooses the study's law); every other field has its one default here, and a
    controller file lists only the values it changes (docs/direction-faults.md has each
    rule's reason and what it bought).
    """

    #: robust: per-joint estimate b of the actuator gain (sign and efficiency) from the
    #: torque the measured motion implies, tau = sat(tau0 / b); at 100 Hz the literal law
    #: loses the arm after a reversal. paper: the literal Nussbaum law tau = N(zeta) tau0,
    #: zeta' = sigma s tau0.
    mode: str
    #: A sample opens an "event" when the unexplained torque jumps by more than step_nm
    #: (N*m) and by more than step_gate x |dtau|: above the ~0.3 N*m per-sample model
    #: noise and above what a +-50 % mass error explains.
    step_nm: float = 1.0
    step_gate: float = 0.5
    #: Per-sample noise floor (N*m) of the event test: measured p99 of the unexplained
    #: torque change in fault-free runs is 0.05-0.3 N*m.
    noise_nm: float = 0.3
    #: "Gain change" must fit the event this many times better than "disturbance step"
    #: (scale-independent hysteresis), and within event_samples samples.
    evidence_ratio: float = 4.0
    event_samples: float = 5.0
    #: Relative change of b acted on; smaller changes are left to the ESO.
    update_threshold: float = 0.2
    #: |b| is kept in [min_gain, max_gain]: the applied gain 1/b never exceeds 5.
    min_gain: float = 0.2
    max_gain: float = 2.0
    #: After a change of b, s decays at >= reaching_rate_s (1/s) on that arm for
    #: boost_time_s (s): the paper's K gives M_jj/K_j ~ 0.3 s, too slow for 0.6 s
    #: recovery; 20/s was best of 20 and 40 in the sweep (40 rings at 100 Hz).
    reaching_rate_s: float = 20.0
    boost_time_s: float = 0.3
    #: Slow magnitude tracking between events (sign kept): RLS memory (s) and ridge
    #: (N*m^2) towards "no change" so that weak excitation moves nothing.
    rls_time_s: float = 0.1
    ridge_nm2: float = 1.0
    #: Excitation probe: +-probe_nm (N*m) alternating each sample, added to tau0 on a
    #: joint whose s kept its sign for probe_after samples (eta sign(s) does not chatter
    #: there, so a weak actuator would be found only slowly). Moves the joint by ~0.02 deg.
    probe_nm: float = 0.5
    probe_after: float = 3.0
    #: A torque change of another joint of the arm counts as coupling_gate x |dtau_k| of
    #: noise in the event test and lowers that sample's weight in the slow tracking (mass
    #: errors make M_nom M_true^-1 non-diagonal: up to 0.16 between shoulder and elbow at
    #: mass x0.5); 0.12 delays simultaneous reversals.
    coupling_gate: float = 0.08
    #: While an undecided event looks like a reversal, |applied gain| <= caution_max_gain,
    #: and a joint whose gain 1/b exceeds caution_coast_gain (a weak actuator) coasts for
    #: that sample: pushing a restored weak actuator 1/|b| times too hard the wrong way is
    #: worse than no torque (coasting every joint instead costs the paper's p3 0.6 deg
    #: when the force is removed).
    caution_max_gain: float = 1.0
    caution_coast_gain: float = 1.5
    #: The slow tracking may change the sign of b (a small-torque joint no event sees)
    #: only with this much excitation (N*m^2, sum of dtau^2 in memory).
    flip_info_nm2: float = 5.0
    #: A sign change of b must lie flip_z standard errors (from the samples' noise and
    #: coupling variances) beyond 0.
    flip_z: float = 1.0
    #: Sensor noise (the description's `sensors` block: noise levels, encoder counts,
    #: differenced velocity) is Gaussian where the model's error is not: where it
    #: dominates a joint's measured torque, a sign change needs sensor_flip_z standard
    #: errors (and any change of b that much significance), and an event may take up to
    #: sensor_event_samples samples, each saying less (docs/sensors.md).
    sensor_flip_z: float = 3.0
    sensor_event_samples: float = 12.0
    #: The largest tool force (N) that must never read as a reversal. A first event
    #: sample whose unexplained torque exceeds what such a force could make at that joint
    #: (x (1 + mass_gate) for a +-50 % mass error, plus coupling) is decided at once; 0
    #: disables. mass_gate: the mass error's share of a torque change.
    max_wrench_n: float = 30.0
    mass_gate: float = 0.7
    #: A joint whose |s| (rad/s) exceeds this and grows opens an event even without a
    #: step: under sensor noise a reversal need not show as one step above the noise.
    runaway_s_rad_s: float = 1.0
