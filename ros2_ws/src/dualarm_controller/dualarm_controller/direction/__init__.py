"""Control-direction (and efficiency) estimation from the controller's own signals.

In `robust` direction mode the sliding-mode laws apply tau = sat(tau0 / b), with b the
estimate kept here of each joint's actuator gain (sign and efficiency). Once per
control period `DirectionEstimator.update` takes the new measurement and what the law
sent, measures the torque the plant received, r = M dq'/dt + C dq + G, and tests its
unexplained part: a step opens an event that decides between "a disturbance step" and
"a change of gain"; between events a slow least squares tracks |b|. b stays within
[min_gain, max_gain] in size and moves only on evidence. Only q, dq, the controller's
own commands and the nominal model are used: never Pi, the true masses or the true
disturbance. The theory, each rule's reason and what it bought are in
docs/direction-faults.md (the sensor-noise part in docs/sensors.md).

The parts: config (DirectionConfig, the estimator's tunables), records (what one period
hands in and out: Reading, SentCommand, DirectionEstimate, ProbeState), noise (what the
sensors' noise does to the measured torque), evidence (the slow magnitude tracking, the
open events and their fit) and estimator (DirectionEstimator, one update per period).
"""
