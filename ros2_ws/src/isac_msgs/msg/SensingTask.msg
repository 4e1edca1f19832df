# A sensing task: points whose received beam-pattern gain (12) must reach a threshold over a time
# window (beyond the paper: tasks arrive in flight). The scenario's own sensing area is task 0.
uint32 task_id                         # unique among the active tasks; 0 is the scenario's area
geometry_msgs/Point[] points           # sensing points o_j [m], z = 0 (a rectangle sampled on its grid, or a list)
float64 gain_threshold_w               # Theta^th for every point of the task [W], eq. (22a)
float64 start_s                        # plan time the gain is required from [s] (the request's own start)
float64 end_s                          # plan time the requirement ends [s]
float64 request_s                      # plan time the task was requested (0 for task 0)
string description                     # how it was given ("rectangle 40 x 20 m at (560, 470), 8 m grid", "points")
