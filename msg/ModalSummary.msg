# Modes of the model a plant simulation uses.

std_msgs/Header header        # stamp: time the model was built; frame_id: plant node
float64[] natural_frequency   # natural frequencies, in Hz, ascending, one per mode
float64[] damping_ratio       # modal damping ratios (dimensionless), one per mode
float64[] modal_mass          # modal masses including the load, in kg, one per mode
string[] character            # axial, radial or mixed, one per mode
string model                  # model in use: fe, ritz, rod, radial or axisymmetric
