# Plant state machine. Latched on /uav/flight_status.
std_msgs/Header header
string state                      # "waiting" / "flying" / "complete" / "aborted"
float64 t                         # sim time since the plan started [s]
float64 horizon_s                 # T of the plan being flown [s]
float64 final_position_error_m    # |p(T) - p_F| [m] (valid in "complete"/"aborted")
string message                    # reason for an abort or a rejected plan
float64 saturation_time_s         # plant time with at least one rotor clamped to [0, xi_max^2] so far [s]
float64[] rotor_saturation_time_s # the same per rotor i = 1..4 [s] (empty while waiting)
uint32 plan_revision              # revision of the plan in force (0 = the initial plan; see ControlProfile.revision)
uint32[] adopted_revisions        # every revision adopted so far, in order (the initial plan's 0 first)
float64[] adoption_times_s        # plan time at which each was adopted: its first slot's start boundary [s]
uint32 revisions_refused          # revisions that arrived after their first slot boundary had been entered
