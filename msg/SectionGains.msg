# Gains applied by the amplifier to the common command, one per channel (section or group).

std_msgs/Header header   # stamp: time at which the gains took effect; frame_id: amplifier node
float64[] gains          # dimensionless gains in V/V, one per amplifier channel, channel order
string source            # who set them: default, set_gains, optimize_gains, retune, parameter
float64 residual         # least-squares residual of the optimisation that gave them; 0 if none, in (m/V)^2
