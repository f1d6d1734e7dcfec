# Frequency response from I inputs to one output, identified from a sweep or computed by a model.
# Layout of real, imag and coherence: input-major, element [i * F + f] belongs to input i
# and frequency line f, where F = len(frequency).

std_msgs/Header header   # stamp: time at which the estimate was made; frame_id: producing node
uint32 sweep_id          # sweep the estimate comes from; 0 for a model response
float64[] frequency      # F frequency lines, in Hz, strictly increasing
string[] inputs          # I input names (for example section_1 .. section_5)
string output            # output name (for example tip_displacement)
float64[] real           # real part of H, I * F values, input-major, in unit
float64[] imag           # imaginary part of H, I * F values, input-major, in unit
float64[] coherence      # magnitude-squared coherence in [0, 1], I * F values, input-major; 1 for a model
float64[] noise          # standard deviation of each estimate of H, I * F values, input-major, in unit; empty if unknown
string unit              # unit of H, for example m/V
