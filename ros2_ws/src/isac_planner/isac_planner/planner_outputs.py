"""What the planner node publishes and logs, without rclpy: the node hands in its publishers (by
topic name, isac_common.topics), its clock and logger; each method turns one plain record (a plan, a
progress report, a replan report, a sensing-task decision) into its messages (isac_planner.conversions)
and its log line.  PlannerStatus headers are on sim time (docs/CONTRACTS.md): the latest ``/clock``
(``sim_stamp``), before the plant's clock starts the clock's start (plan time 0: planning precedes
t = 0)."""
from __future__ import annotations

from typing import Any, Callable

from builtin_interfaces.msg import Time

from isac_beamformer.conversions import scenario_to_msg, sensing_tasks_to_msg
from isac_common import topics
from isac_common.scenario import Scenario
from isac_common.simtime import stamp_ns
from isac_common.plan import plan_to_messages
from isac_planner.conversions import (as_published, disturbance_estimate_msg, path_msg, plan_of, progress_line,
                                      replan_status_msg, schedule_msg, status_msg, task_status_msg)

# the node's publishers: (type, topic)
def output_topics() -> tuple[tuple[Any, str], ...]:
    from nav_msgs.msg import Path
    from isac_msgs.msg import (BeamformingSchedule, ControlProfile, DisturbanceEstimate, PlannerStatus,
                               Scenario as ScenarioMsg, SensingTasks, Waypoints)
    return ((PlannerStatus, topics.PLANNER_STATUS), (ScenarioMsg, topics.SCENARIO),
            (ControlProfile, topics.PLAN_CONTROL_PROFILE), (Waypoints, topics.PLAN_WAYPOINTS), (Path, topics.PLAN_PATH),
            (BeamformingSchedule, topics.PLAN_BEAMFORMING), (DisturbanceEstimate, topics.DISTURBANCE_ESTIMATE),
            (SensingTasks, topics.SENSING_TASKS))


# the latched plan topics in publishing order: the profile first, then the waypoints (same stamp:
# the plant pairs them), the path and the beams
PLAN_TOPICS = (topics.PLAN_CONTROL_PROFILE, topics.PLAN_WAYPOINTS, topics.PLAN_PATH, topics.PLAN_BEAMFORMING)


class PlannerOutputs:
    def __init__(self, pubs: dict[str, Any], scenario: Scenario, scheme: Callable[[], str],
                 now: Callable[[], Any], log: Any) -> None:
        self.pubs, self.scenario, self.scheme, self.now, self.log = pubs, scenario, scheme, now, log
        start = stamp_ns(0.0)
        self.sim_stamp = Time(sec=start // 1_000_000_000, nanosec=start % 1_000_000_000)

    def scenario_msg(self) -> None:
        msg = scenario_to_msg(self.scenario)
        msg.header.stamp = self.now()
        self.pubs[topics.SCENARIO].publish(msg)

    def plan(self, res: Any) -> None:
        """The latched plan topics of a plan or revision, one stamp (the plant pairs them by it)."""
        stamp, scn = self.now(), self.scenario
        plan = plan_of(res, scn)
        waypoints, profile = plan_to_messages(plan, scn.altitude, stamp)
        msgs = (profile, waypoints, path_msg(plan, scn, stamp), schedule_msg(plan, scn, stamp))
        for name, msg in zip(PLAN_TOPICS, msgs):
            self.pubs[name].publish(msg)

    def progress(self, p: Any) -> None:
        self.pubs[topics.PLANNER_STATUS].publish(status_msg(as_published(p), self.sim_stamp))
        line = progress_line(p)
        if line is not None:
            self.log.info(line)

    def replan(self, r: Any) -> None:
        """A ReplanReport (isac_planner.replan_session) as a PlannerStatus and a log line."""
        self.pubs[topics.PLANNER_STATUS].publish(replan_status_msg(
            self.scheme(), r.revision, r.first_slot, r.latency_s, r.outcome, r.counts, r.message, self.sim_stamp,
            r.kind, r.trigger_slot))
        # two call sites: rclpy fixes a call site's severity on its first call (a second severity from
        # the same line raises "Logger severity cannot be changed between calls", which killed the
        # replan thread at its first non-adopted replan)
        if r.outcome in ('adopted', 'triggered', 'requested'):
            self.log.info(r.text)
        else:
            self.log.warning(r.text)

    def task_decision(self, task_id: int, outcome: str, first: int, latency_s: float, reason: str) -> None:
        """A sensing-task decision as a PlannerStatus (phase sensing_task; recorded: the metrics list
        refusals)."""
        self.pubs[topics.PLANNER_STATUS].publish(task_status_msg(self.scheme(), task_id, outcome, first, latency_s,
                                                                 reason, self.sim_stamp))

    def tasks(self, tasks: list) -> None:
        """The latched task set."""
        self.pubs[topics.SENSING_TASKS].publish(sensing_tasks_to_msg(tasks, self.sim_stamp))

    def estimate(self, est: Any, stamp: Any) -> None:
        self.pubs[topics.DISTURBANCE_ESTIMATE].publish(disturbance_estimate_msg(est, stamp))
