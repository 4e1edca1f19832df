"""The world node's messages from plain records, without rclpy: the ground truth of a tick
(UserPositions), the reports received at a tick (UserReports) and a sensing-task request
(AddSensingTask.Request), all stamped in sim time (isac_common.simtime)."""
from __future__ import annotations

from typing import Any

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Vector3

from isac_common.reports import Reporter
from isac_common.simtime import stamp_ns
from isac_common.task_requests import TaskRequest
from isac_common.world import World


def stamp(t_plan: float) -> Time:
    ns = stamp_ns(t_plan)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def truth_msg(world: World, t: float) -> Any:
    """UserPositions: the true positions, velocities and presence at plan time ``t``."""
    from isac_msgs.msg import UserPositions
    msg = UserPositions()
    msg.header.stamp, msg.header.frame_id = stamp(t), 'map'
    p, v, here = world.positions(t), world.velocities(t), world.present(t)
    msg.user_ids = list(range(world.num_users))
    msg.present = [bool(x) for x in here]
    msg.positions = [Point(x=float(x), y=float(y), z=0.0) for x, y in p]
    msg.velocities = [Vector3(x=float(x), y=float(y), z=0.0) for x, y in v]
    return msg


def reports_msg(reporter: Reporter, k: int) -> Any:
    """UserReports: the reports received at receipt tick ``k``."""
    from isac_msgs.msg import UserReport, UserReports
    msg = UserReports()
    msg.header.stamp, msg.header.frame_id = stamp(reporter.model.receipt_time(k)), 'map'
    for r in reporter.tick(k):
        msg.reports.append(UserReport(
            user_id=r.user_id, present=r.present, report_stamp=stamp(r.t_report),
            position=Point(x=float(r.position[0]), y=float(r.position[1]), z=0.0),
            covariance=[float(c) for c in r.covariance.ravel()]))
    return msg


def task_msg(req: TaskRequest) -> Any:
    """The AddSensingTask request of a task of the tasks file."""
    from isac_msgs.srv import AddSensingTask
    msg = AddSensingTask.Request(task_id=req.task_id, gain_threshold_dbm=req.gain_threshold_dbm,
                                 start_s=req.start_s, end_s=req.end_s)
    if req.is_rectangle:
        msg.center = Point(x=req.center[0], y=req.center[1], z=0.0)
        msg.size_x_m, msg.size_y_m, msg.grid_spacing_m = req.size_x_m, req.size_y_m, req.grid_spacing_m
    else:
        msg.points = [Point(x=x, y=y, z=0.0) for x, y in req.points]
    return msg
