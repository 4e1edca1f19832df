"""Test-local: write a small synthetic mission bag with rosbags directly, from known
trajectories and series whose metrics are known in closed form.

- plan: circle of radius R about C, one turn over the horizon T; actual: the same angle
  at radius R + d(t), d(t) = D0 + D1 sin(4 pi t / T)  ->  tracking error d(t):
  RMS sqrt(D0^2 + D1^2 / 2), max D0 + D1; final position error d(T) = D0.
- plan beams: 4 slots of unequal lengths -> planned average = duration-weighted mean
  (``beams=True``: real beams :func:`synthetic_beams` in the slots, the rate along the plan).
- comm rates: weighted sum 2 + t/T (linear: trapezoid exact) -> actual average 2.5.
- beam-pattern gain at target 0: th (1 + 0.5 sin(2 pi t / T)): below threshold on
  (T/2, T) -> 10 s for T = 20, min margin 10 log10(0.5); other targets at 2 th.
- optional ``dip=(j, c, h, depth)``: target j's gain th (2 - depth tri(t)), tri the unit
  triangle of half-width h at c: below threshold on |t - c| < h (1 - 1/depth), lowest
  margin 10 log10(2 - depth) at t = c (:func:`dip_interval`).
- header stamps are sim time, plan start at sim time ``t0`` (FlightStatus says so);
  bag receive times run at half speed (real-time factor 2) -> flight wall time T / 2.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

T = 20.0
R, C = 100.0, (500.0, 600.0)
D0, D1 = 2.0, 1.0
TH = 1e-6
SLOTS = [(0.0, 2.0, 1.0), (2.0, 5.0, 2.0), (5.0, 12.0, 3.0), (12.0, 20.0, 4.0)]
WALL0_NS = 1_700_000_000 * 10**9
ALTITUDE = 100.0

EXPECTED = {
    'tracking_rms_error_m': math.sqrt(D0**2 + D1**2 / 2),
    'tracking_max_error_m': D0 + D1,
    'final_position_error_m': D0,
    'planned_avg_rate': sum((b - a) * w for a, b, w in SLOTS) / T,
    'actual_avg_rate': 2.5,
    'time_below_threshold_s': T / 2,
    'min_gain_margin_db': 10 * math.log10(0.5),
    'planning_wall_time_s': 12.25,
    'flight_wall_time_s': T / 2,
}


def typestore():
    """Kilted store + isac_msgs from the installed .msg files (ament index)."""
    ts = get_typestore(Stores.ROS2_KILTED)
    types = {}
    for prefix in os.environ['AMENT_PREFIX_PATH'].split(os.pathsep):
        msg_dir = Path(prefix) / 'share' / 'isac_msgs' / 'msg'
        if msg_dir.is_dir():
            for f in sorted(msg_dir.glob('*.msg')):
                types.update(get_types_from_msg(f.read_text(), f'isac_msgs/msg/{f.stem}'))
            break
    ts.register(types)
    return ts


def planned(t: np.ndarray) -> np.ndarray:
    a = 2 * math.pi * t / T
    return np.c_[C[0] + R * np.cos(a), C[1] + R * np.sin(a)]


def actual(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities of the actual flight."""
    a, w = 2 * math.pi * t / T, 2 * math.pi / T
    r = R + D0 + D1 * np.sin(4 * math.pi * t / T)
    dr = D1 * 4 * math.pi / T * np.cos(4 * math.pi * t / T)
    pos = np.c_[C[0] + r * np.cos(a), C[1] + r * np.sin(a)]
    vel = np.c_[dr * np.cos(a) - r * w * np.sin(a), dr * np.sin(a) + r * w * np.cos(a)]
    return pos, vel


def max_speed() -> float:
    t = np.linspace(0, T, 200001)
    return float(np.hypot(*actual(t)[1].T).max())


def dip_interval(dip: tuple[int, float, float, float]) -> tuple[float, float]:
    """The closed-form interval below threshold of a ``dip`` (see the module docstring)."""
    _j, c, h, depth = dip
    w = h * (1 - 1 / depth)
    return c - w, c + w


N_ANT = 8


def synthetic_beams(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Beams of slot n (``beams=True``): W (2 users, N) of 0.4 W, Gd (N, N) PSD of 0.1 W."""
    rng = np.random.default_rng(100 + n)
    W = rng.normal(size=(2, N_ANT)) + 1j * rng.normal(size=(2, N_ANT))
    W *= np.sqrt(0.4 / np.sum(np.abs(W) ** 2))
    v = rng.normal(size=N_ANT) + 1j * rng.normal(size=N_ANT)
    G = np.outer(v, v.conj())
    return W, G * (0.1 / np.trace(G).real)


class _Defaulting(dict):
    """The typestore's message classes, each filling the fields a call leaves out with the
    message default (0, 0.0, '', False, an empty array): the bag is written with today's .msg
    definitions while this helper names only the fields its metrics need."""

    def __init__(self, types: dict) -> None:
        super().__init__(types)

    def __getitem__(self, name: str) -> object:
        cls = dict.__getitem__(self, name)
        fields = getattr(cls, '__dataclass_fields__', None)
        if not fields:
            return cls

        def make(**kw: object) -> object:
            for f, spec in fields.items():
                if f in kw or f.startswith('__'):
                    continue
                t = str(spec.type)
                if 'ndarray' in t:
                    kw[f] = np.array([], dtype=np.uint32 if 'uint32' in t else
                                     (np.int32 if 'int32' in t else np.float64))
                elif t in ('int', "<class 'int'>"):
                    kw[f] = 0
                elif t in ('float', "<class 'float'>"):
                    kw[f] = 0.0
                elif t in ('str', "<class 'str'>"):
                    kw[f] = ''
                elif t in ('bool', "<class 'bool'>"):
                    kw[f] = False
            return cls(**kw)
        return make


# ``world=True``: the ground truth isac/world/users at 10 Hz: user m at USERS0[m] + WORLD_V[m] t,
# user 1 leaves at WORLD_LEAVE_S (present false from then on); and the users' reports isac/users,
# received every REPORT_PERIOD_S from t = 0: the truth REPORT_LATENCY_S earlier (held at t = 0 before
# it) plus REPORT_OFFSET[m]
USERS0 = np.array([[400.0, 500.0], [600.0, 700.0]])
WORLD_V = np.array([[3.0, 1.0], [-2.0, -4.0]])
WORLD_LEAVE_S = 12.0
REPORT_PERIOD_S, REPORT_LATENCY_S = 0.5, 0.3
REPORT_OFFSET = np.array([[1.5, -2.0], [-0.5, 3.0]])


def true_users(t: float) -> tuple[np.ndarray, np.ndarray]:
    """The synthetic world's users at mission time t: positions (2, 2), present (2,)."""
    return USERS0 + WORLD_V * t, np.array([True, t < WORLD_LEAVE_S - 1e-9])


def write_bag(path: Path, t0: float = 1.0, topics: set[str] | None = None,
              storage: StoragePlugin = StoragePlugin.MCAP,
              dip: tuple[int, float, float, float] | None = None, beams: bool = False,
              world: bool = False) -> Path:
    """The synthetic mission bag at ``path``; ``topics`` limits what is written."""
    ts = typestore()
    M = _Defaulting(ts.types)
    Time, Header, Point, Vector3 = (M['builtin_interfaces/msg/Time'], M['std_msgs/msg/Header'],
                                    M['geometry_msgs/msg/Point'], M['geometry_msgs/msg/Vector3'])

    def hdr(t_mission: float) -> object:
        ns = int(round((t_mission + t0) * 1e9))
        return Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id='map')

    def pt(x: float, y: float, z: float = 0.0) -> object:
        return Point(x=float(x), y=float(y), z=float(z))

    def wall(t_mission: float) -> int:
        return WALL0_NS + int(round(t_mission * 0.5e9))

    targets = [pt(500, 600), pt(540, 610), pt(460, 590)]
    goal = planned(np.array([T]))[0]
    start = planned(np.array([0.0]))[0]
    f64 = lambda v: np.asarray(v, dtype=np.float64)  # noqa: E731
    out: list[tuple[int, str, str, object]] = []  # (receive ns, topic, type, msg)

    scn = M['isac_msgs/msg/Scenario'](
        header=hdr(-1.0), name='synthetic', altitude=ALTITUDE, num_antennas=8, p_max_w=1.0, beta0=1e-4,
        noise_power_w=1e-12, path_loss_exponent=2.0, v_max=40.0,
        users=[pt(*u) for u in USERS0], user_weights=f64([0.5, 0.5]), targets=targets,
        gain_thresholds_w=f64([TH] * 3), start=pt(*start, ALTITUDE), goal=pt(*goal, ALTITUDE),
        horizon_s=T, num_slots=len(SLOTS))
    out.append((wall(-2.0), '/isac/scenario', 'isac_msgs/msg/Scenario', scn))
    for k, el in enumerate((1.5, 12.25)):
        st = M['isac_msgs/msg/PlannerStatus'](
            header=hdr(-1.5 + k), scheme='P2', phase='trajectory' if k == 0 else 'done', outer_iteration=k,
            inner_iteration=0, avg_rate=2.9, penalty=1.0, max_constraint_violation=0.0, elapsed_s=el,
            converged=k == 1, message='')
        out.append((wall(-1.5 + k), '/isac/planner/status', 'isac_msgs/msg/PlannerStatus', st))
    tw = np.linspace(0, T, 2001)
    pw = planned(tw)
    zeros = [Vector3(x=0.0, y=0.0, z=0.0) for _ in tw]
    wp = M['isac_msgs/msg/Waypoints'](header=hdr(-0.5), scheme='P2', t=f64(tw),
                                      position=[pt(x, y, ALTITUDE) for x, y in pw],
                                      velocity=zeros, acceleration=zeros, attitude=zeros)
    out.append((wall(-0.5), '/isac/plan/waypoints', 'isac_msgs/msg/Waypoints', wp))
    slots = []
    for n, (a, b, wsr) in enumerate(SLOTS):
        W, G = synthetic_beams(n) if beams else (np.zeros((2, 0)), np.zeros((0, 0)))
        slots.append(M['isac_msgs/msg/SlotBeamforming'](
            header=hdr(-0.5), slot=n, slot_start_s=a, slot_end_s=b, uav_position=pt(*planned(np.array([b]))[0]),
            num_antennas=N_ANT if beams else 0, num_users=2, w_real=f64(W.real.ravel()), w_imag=f64(W.imag.ravel()),
            gd_real=f64(G.real.ravel()), gd_imag=f64(G.imag.ravel()),
            user_rates=f64([wsr, wsr]), weighted_sum_rate=wsr, target_gains_w=f64([1.2 * TH, 2 * TH, 2 * TH]),
            power_w=1.0, sca_iterations=3, solve_time_s=0.1, status='planned', message=''))
    sched = M['isac_msgs/msg/BeamformingSchedule'](header=hdr(-0.5), scheme='P2', slots=slots)
    out.append((wall(-0.5), '/isac/plan/beamforming', 'isac_msgs/msg/BeamformingSchedule', sched))

    def status(state: str, t: float, err: float) -> object:
        extra = {}
        if 'saturation_time_s' in getattr(M['isac_msgs/msg/FlightStatus'], '__dataclass_fields__', {}):
            extra = {'saturation_time_s': 0.0, 'rotor_saturation_time_s': f64([0.0] * 4)}
        return M['isac_msgs/msg/FlightStatus'](header=hdr(t), state=state, t=t, horizon_s=T,
                                               final_position_error_m=err, message=state, **extra)
    out.append((wall(0.0), '/uav/flight_status', 'isac_msgs/msg/FlightStatus', status('flying', 0.0, float('nan'))))
    to = np.round(np.arange(0, 2001) * 0.01, 10)
    pa, va = actual(to)
    Odometry = M['nav_msgs/msg/Odometry']
    Pose, PoseCov, Twist, TwistCov, Quat = (M['geometry_msgs/msg/Pose'], M['geometry_msgs/msg/PoseWithCovariance'],
                                            M['geometry_msgs/msg/Twist'], M['geometry_msgs/msg/TwistWithCovariance'],
                                            M['geometry_msgs/msg/Quaternion'])
    for t, p, v in zip(to, pa, va):
        od = Odometry(header=hdr(t), child_frame_id='base_link',
                      pose=PoseCov(pose=Pose(position=pt(p[0], p[1], ALTITUDE),
                                             orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0)),
                                   covariance=np.zeros(36)),
                      twist=TwistCov(twist=Twist(linear=Vector3(x=v[0], y=v[1], z=0.0),
                                                 angular=Vector3(x=0.0, y=0.0, z=0.0)),
                                     covariance=np.zeros(36)))
        out.append((wall(t), '/uav/odometry', 'nav_msgs/msg/Odometry', od))
    tr = np.round(np.arange(0, 401) * 0.05, 10)
    for t in tr:
        wsr = 2.0 + t / T
        g = [TH * (1 + 0.5 * math.sin(2 * math.pi * t / T)), 2 * TH, 2 * TH]
        if dip is not None:
            j, c, h, depth = dip
            g[j] = TH * (2 - depth * max(0.0, 1 - abs(t - c) / h))
        rates = M['isac_msgs/msg/CommRates'](header=hdr(t), uav_position=pt(0, 0), user_rates=f64([wsr, wsr]),
                                             weighted_sum_rate=wsr, slot=0)
        gains = M['isac_msgs/msg/BeamPatternGain'](
            header=hdr(t), uav_position=pt(0, 0), gains_w=f64(g), thresholds_w=f64([TH] * 3),
            min_margin_db=10 * math.log10(min(g) / TH), violated=min(g) < TH, slot=0)
        out.append((wall(t) + 1, '/isac/comm/rates', 'isac_msgs/msg/CommRates', rates))
        out.append((wall(t) + 2, '/isac/sensing/beam_pattern_gain', 'isac_msgs/msg/BeamPatternGain', gains))
    if world:
        for t in np.round(np.arange(0, 201) * 0.1, 10):
            xy, present = true_users(t)
            msg = M['isac_msgs/msg/UserPositions'](
                header=hdr(t), user_ids=np.array([0, 1], dtype=np.uint32), present=np.array(present, dtype=bool),
                positions=[pt(*p) for p in xy], velocities=[Vector3(x=float(v[0]), y=float(v[1]), z=0.0)
                                                            for v in WORLD_V])
            out.append((wall(t) + 4, '/isac/world/users', 'isac_msgs/msg/UserPositions', msg))
        for rx in np.round(np.arange(0, 41) * REPORT_PERIOD_S, 10):
            t_rep = rx - REPORT_LATENCY_S
            xy, present = true_users(max(t_rep, 0.0))
            reports = [M['isac_msgs/msg/UserReport'](
                user_id=m, present=bool(present[m]), report_stamp=hdr(t_rep).stamp,
                position=pt(*(xy[m] + REPORT_OFFSET[m])), covariance=np.zeros(4)) for m in range(2)]
            out.append((wall(rx) + 5, '/isac/users', 'isac_msgs/msg/UserReports',
                        M['isac_msgs/msg/UserReports'](header=hdr(rx), reports=reports)))
    out.append((wall(T) + 3, '/uav/flight_status', 'isac_msgs/msg/FlightStatus', status('complete', T, D0)))

    if topics is not None:
        out = [o for o in out if o[1] in topics]
    with Writer(path, version=9, storage_plugin=storage) as writer:
        conns = {}
        for _t, topic, typ, _m in out:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, typ, typestore=ts)
        for t_ns, topic, typ, msg in sorted(out, key=lambda o: o[0]):
            writer.write(conns[topic], t_ns, ts.serialize_cdr(msg, typ))
    return path


def write_params(out_dir: Path, seed: int = 7, beam_mode: str = 'online', bounds: dict | None = None) -> Path:
    """A params.yaml next to the bag, as ``isac mission`` writes it (only the keys the
    analysis reads: provenance, and the flight verdict's bounds: the shipped ones, or
    ``bounds`` over them)."""
    import yaml
    from isac_bringup.paths import mission_params_path
    from isac_analysis.verdict import SECTION
    verdict = yaml.safe_load(mission_params_path().read_text())[SECTION]['ros__parameters']
    p = Path(out_dir) / 'params.yaml'
    p.write_text(yaml.safe_dump({'plant': {'ros__parameters': {'seed': seed}},
                                 'isac_beamformer': {'ros__parameters': {'beam_mode': beam_mode}},
                                 SECTION: {'ros__parameters': {**verdict, **(bounds or {})}}}))
    return p
