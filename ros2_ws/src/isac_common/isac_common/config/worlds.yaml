# Named world profiles of a mission (isac_common.world): `isac mission --world NAME --seed N`.
# The one home of their numbers (docs/CONTRACTS.md "World profiles" points here). A profile and a
# seed make the users' true tracks for the scenario's horizon, deterministically (the seed's
# 'world.tracks' stream, isac_common.seeds); after the horizon every user holds its last position.
# "The users' box" is the axis-aligned bounding box of the scenario's user positions.
#
#   static  every user at its scenario position at all t, all present (the paper; the default).
#           A scenario's own `user_tracks` are flown with this profile only.
#   walk    speed_mps at all t. Each user starts at its scenario position with a heading uniform in
#           [0, 360) deg and draws a new uniform heading every heading_interval_s (t = 10 s, 20 s, ...).
#           It stays in the users' box grown by margin_m: at an edge it reflects (the velocity's normal
#           component flips, the speed stays).
#   drive   Each user drives one straight road: the line through its scenario position at a heading
#           uniform in [0, 180) deg, cut by the users' box grown by margin_m (100 m), at a constant speed
#           uniform in [speed_min_mps, speed_max_mps], starting in a random sense along the road. At either
#           end of the cut road it makes a U-turn (instantaneous reversal, same speed, same road).
#   churn   Users stand at their scenario positions. Each is in the service at t = 0, stays for a time
#           drawn exponential with mean mean_present_s, leaves for one drawn exponential with mean
#           mean_absent_s (at least min_absent_s), rejoins, and so on (leave rate 1/mean_present_s).
profiles:
  static:
    description: the paper's world, nothing moves, every user present
    kind: static
  walk:
    description: pedestrians at 1.5 m/s, a new random heading every 10 s, reflected 20 m outside the users' box
    kind: walk
    speed_mps: 1.5
    heading_interval_s: 10.0
    margin_m: 20.0
  drive:
    description: vehicles at 8-15 m/s on straight roads through their positions, U-turn 100 m outside the users' box
    kind: drive
    speed_min_mps: 8.0
    speed_max_mps: 15.0
    margin_m: 100.0
  churn:
    description: standing users that leave the service and rejoin at random times
    kind: churn
    mean_present_s: 15.0
    mean_absent_s: 5.0
    min_absent_s: 1.0
