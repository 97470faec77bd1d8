"""Timers on sim time advance with /clock only; wall timers run on their own."""

from __future__ import annotations

from dualarm_msgs_util import runtime as rt


def _clock(sec: int, nsec: int) -> object:
    msg = rt.message_type("rosgraph_msgs/msg/Clock")()
    msg.clock.sec, msg.clock.nanosec = sec, nsec
    return msg


def test_sim_time_timer_follows_clock(executor: rt.Executor) -> None:
    sim = rt.create_node("sim")
    ctrl = rt.create_node("ctrl", parameter_overrides={"use_sim_time": True})
    assert ctrl.get_parameter("use_sim_time").value is True
    assert ctrl.get_clock().now().nanoseconds == 0
    fired: list[int] = []
    ctrl.create_timer(0.1, lambda: fired.append(ctrl.get_clock().now().nanoseconds))
    clock_pub = sim.create_publisher(rt.message_type("rosgraph_msgs/msg/Clock"), "/clock",
                                     rt.QOS_CLOCK)
    executor.add_node(sim)
    executor.add_node(ctrl)
    assert executor.spin_until(lambda: clock_pub.get_subscription_count() == 1, 10)
    for _ in range(5):  # wall time passes, sim time does not: no firing
        executor.spin_once(0.05)
    assert fired == []

    def advance(sec: int, nsec: int) -> None:
        clock_pub.publish(_clock(sec, nsec))
        target = sec * 1_000_000_000 + nsec
        assert executor.spin_until(lambda: ctrl.get_clock().now().nanoseconds == target, 10)
        executor.spin_once(0.01)

    advance(0, 50_000_000)
    assert fired == []
    advance(0, 100_000_000)
    assert fired == [100_000_000]
    advance(0, 150_000_000)
    assert fired == [100_000_000]
    advance(0, 450_000_000)  # jumps over two periods: fires once, skips the missed ones
    assert fired == [100_000_000, 450_000_000]
    advance(0, 500_000_000)
    assert fired == [100_000_000, 450_000_000, 500_000_000]
    stamp = ctrl.get_clock().now().to_msg()
    assert (stamp.sec, stamp.nanosec) == (0, 500_000_000)


def test_wall_timer_fires_and_cancels(executor: rt.Executor) -> None:
    node = rt.create_node("walltimer")
    ticks: list[int] = []
    timer = node.create_timer(0.01, lambda: ticks.append(1))
    executor.add_node(node)
    assert executor.spin_until(lambda: len(ticks) >= 3, 10)
    timer.cancel()
    n = len(ticks)
    for _ in range(3):
        executor.spin_once(0.02)
    assert len(ticks) == n
    assert node.get_clock().now().nanoseconds > 1_600_000_000 * 10**9
