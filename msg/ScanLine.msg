# One line of a raster scan through the z loop: trace and retrace, each left to right.

std_msgs/Header header   # stamp: when the line ended; frame_id: z_controller node
uint32 scan_id           # scan this line belongs to, > 0
uint32 line              # 0-based line (slow axis)
uint32 lines             # lines of the scan
float64 width_m          # length of the fast axis, in m
float64[] height_trace   # the controller's height per pixel, in m
float64[] height_retrace # the same on the way back
float64[] error_trace    # deflection error per pixel, in m
float64[] error_retrace  # the same on the way back
uint32 contact_lost      # samples of the line with the tip off the surface
uint32 command_limited   # samples of the line with the command at a limit of its range
