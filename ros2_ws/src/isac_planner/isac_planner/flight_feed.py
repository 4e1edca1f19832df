"""What the planner node takes from the flight, without rclpy: the odometry and the applied control
(``/uav/control``) feed the disturbance observer (every mission) and the replan session (isac_planner.
replan_session); every ``observer_every``-th odometry sample the observer's force estimate goes out on
``/uav/disturbance_estimate``; the users' reports (``isac/users``) are held by the session.  Every
message is validated first (isac_common.validation.DropLog: a bad one is logged once per topic and
dropped).  The node subscribes these methods as its callbacks."""
from __future__ import annotations

from typing import Any

from isac_common import topics, validation
from isac_common.simtime import plan_time


class FlightFeed:
    def __init__(self, replan: Any, tasks: Any, out: Any, drops: Any, observer_every: int, num_users: int,
                 limits: Any) -> None:
        self.replan, self.tasks, self.out, self.drops = replan, tasks, out, drops
        self.observer_every, self.num_users, self.limits = observer_every, num_users, limits

    def on_odometry(self, msg: Any) -> None:
        xy = self.drops.admit(topics.ODOMETRY, validation.odometry_state, msg)
        if xy is validation.DROPPED:
            return
        before = self.replan.observer.samples
        self.tasks.fix(plan_time(msg.header.stamp), *xy)     # the sensing-task check's position now
        self.replan.observe(msg, plan_time(msg.header.stamp))
        n = self.replan.observer.samples
        if self.observer_every and n != before and n % self.observer_every == 0:
            est = self.replan.force_estimate()
            if est is not None:
                self.out.estimate(est, msg.header.stamp)

    def on_control(self, msg: Any) -> None:
        u = self.drops.admit(topics.CONTROL, validation.applied_control, msg)
        if u is not validation.DROPPED:
            # the rotors' xi_i^2 tell the rescue trigger a clamped rotor (rescue.control_saturated)
            self.replan.observe_control(u, list(getattr(msg, 'rotor_speeds_squared', ())))

    def on_user_reports(self, msg: Any) -> None:
        """Held by the session until a replan's measurement reaches their receipt stamp (sim time)."""
        reports = self.drops.admit(topics.USER_REPORTS, validation.user_reports, msg, self.num_users, self.limits)
        if reports is validation.DROPPED or not reports:
            return
        self.replan.hold_reports(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec, reports)
