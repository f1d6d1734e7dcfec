# Progress of a raster scan through the z loop.

uint8 IDLE=0             # no scan has run yet
uint8 RUNNING=1          # lines are being scanned
uint8 DONE=2             # every line scanned; message holds the figures
uint8 FAILED=3           # ended by a fault; see message
uint8 CANCELLED=4        # ended on request or by shutdown; the tube was retracted

std_msgs/Header header   # stamp: time of this status; frame_id: z_controller node
uint32 scan_id           # scan this status belongs to, > 0
uint8 state              # one of the constants above
uint32 lines_done        # lines scanned so far
uint32 lines             # lines of the scan
float64 line_rate_hz     # lines per second as scanned (trace and retrace each take half)
string sample            # what is scanned
string message           # the summary when done, the reason otherwise
float64 tracking_rms_m   # rms deflection error over the trace lines so far, in m
float64 tracking_max_m   # largest deflection error over the trace lines so far, in m
float64 retracted_z_m    # tip displacement after a retraction (NaN: not retracted), in m
