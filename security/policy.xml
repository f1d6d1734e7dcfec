<?xml version="1.0" encoding="UTF-8"?>
<!-- The access policy of the suite (SROS2, policy format 0.2.0): one enclave per node and
     one for the operator. A node may publish and subscribe only its own topics and serve or
     call only its own services and actions; `tube-modal security init` puts the namespace
     (ns, here /tube) in, and ros2 security signs one permissions document per enclave. -->
<policy version="0.2.0">
  <enclaves>
    <enclave path="/tube_modal_ros/amplifier">
      <!-- drives the tube: only it writes section_voltages and section_gains, only it serves set_gains -->
      <profiles>
        <profile ns="/tube" node="amplifier">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>drive_status</topic>
            <topic>section_gains</topic>
            <topic>section_voltages</topic>
            <topic>~/transition_event</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>command</topic>
            <topic>section_command</topic>
            <topic>sweep_status</topic>
          </topics>
          <services reply="ALLOW">
            <service>set_gains</service>
            <service>~/change_state</service>
            <service>~/get_available_states</service>
            <service>~/get_available_transitions</service>
            <service>~/get_state</service>
            <service>~/get_transition_graph</service>
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/tube_modal_ros/plant_sim">
      <!-- the simulated tube -->
      <profiles>
        <profile ns="/tube" node="plant_sim">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>displacement</topic>
            <topic>modes</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>section_voltages</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/tube_modal_ros/sensor">
      <!-- the only writer of measured_displacement -->
      <profiles>
        <profile ns="/tube" node="sensor">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>measured_displacement</topic>
            <topic>~/transition_event</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>displacement</topic>
            <topic>section_voltages</topic>
            <topic>sweep_status</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/change_state</service>
            <service>~/get_available_states</service>
            <service>~/get_available_transitions</service>
            <service>~/get_state</service>
            <service>~/get_transition_graph</service>
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/tube_modal_ros/frf_identifier">
      <!-- drives sweeps through the amplifier, estimates the responses -->
      <profiles>
        <profile ns="/tube" node="frf_identifier">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>command</topic>
            <topic>section_command</topic>
            <topic>frequency_response</topic>
            <topic>sweep_status</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/diagnostics</topic>
            <topic>drive_status</topic>
            <topic>measured_displacement</topic>
            <topic>amplifier/transition_event</topic>
            <topic>sensor/transition_event</topic>
          </topics>
          <services reply="ALLOW">
            <service>run_sweep</service>
            <service>abort_sweep</service>
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
          <services request="ALLOW">
            <service>amplifier/get_state</service>
            <service>sensor/get_state</service>
          </services>
          <actions execute="ALLOW">
            <action>sweep</action>
          </actions>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/tube_modal_ros/gain_optimizer">
      <!-- with the operator, the only caller of set_gains -->
      <profiles>
        <profile ns="/tube" node="gain_optimizer">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>frequency_response</topic>
            <topic>section_gains</topic>
            <topic>sweep_status</topic>
          </topics>
          <services reply="ALLOW">
            <service>optimize_gains</service>
            <service>retune</service>
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
          <services request="ALLOW">
            <service>run_sweep</service>
            <service>abort_sweep</service>
            <service>set_gains</service>
          </services>
          <actions execute="ALLOW">
            <action>retune</action>
          </actions>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/tube_modal_ros/z_controller">
      <!-- the z loop: designs from the measurement, scans -->
      <profiles>
        <profile ns="/tube" node="z_controller">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>scan_line</topic>
            <topic>scan_status</topic>
            <topic>scan_image</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>frequency_response</topic>
            <topic>section_gains</topic>
          </topics>
          <services reply="ALLOW">
            <service>design_z_loop</service>
            <service>run_scan</service>
            <service>abort_scan</service>
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
          <actions execute="ALLOW">
            <action>scan</action>
          </actions>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/tube_modal_ros/bag_recorder">
      <!-- reads what it records (bag.topics: any topic of the namespace); writes nothing -->
      <profiles>
        <profile ns="/tube" node="bag_recorder">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>*</topic>
            <topic>/diagnostics</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/tube_modal_ros/operator">
      <!-- the person at the suite, through the ros2 tools or a script whose node is named
           operator: calls every service and action, reads every topic, publishes nothing
           of the suite; the only caller of set_gains besides gain_optimizer, and the only
           one of run_scan, design_z_loop and retune -->
      <profiles>
        <profile ns="/tube" node="operator">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>*</topic>
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services request="ALLOW">
            <service>set_gains</service>
            <service>run_sweep</service>
            <service>abort_sweep</service>
            <service>optimize_gains</service>
            <service>retune</service>
            <service>design_z_loop</service>
            <service>run_scan</service>
            <service>abort_scan</service>
            <service>*/describe_parameters</service>
            <service>*/get_parameter_types</service>
            <service>*/get_parameters</service>
            <service>*/list_parameters</service>
            <service>*/set_parameters</service>
            <service>*/set_parameters_atomically</service>
            <service>*/change_state</service>
            <service>*/get_available_states</service>
            <service>*/get_available_transitions</service>
            <service>*/get_state</service>
            <service>*/get_transition_graph</service>
          </services>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>/_ros2cli*/describe_parameters</service>
            <service>/_ros2cli*/get_parameter_types</service>
            <service>/_ros2cli*/get_parameters</service>
            <service>/_ros2cli*/list_parameters</service>
            <service>/_ros2cli*/set_parameters</service>
            <service>/_ros2cli*/set_parameters_atomically</service>
          </services>
          <actions call="ALLOW">
            <action>sweep</action>
            <action>retune</action>
            <action>scan</action>
          </actions>
        </profile>
      </profiles>
    </enclave>
  </enclaves>
</policy>
