# The PT130 with sections 1-3 on amplifier channel 1 and sections 4-5 on channel 2, as in
# the paper's in-situ tuning (section 6.2); 0.76 mm steel disk.
/**:
  ros__parameters:
    scanner:
      name: pt130_two_groups
      material: PIC151
      tube: {length_mm: 30.0, inner_diameter_mm: 9.0, outer_diameter_mm: 10.0}
      sections:
        count: 5
        gap_mm: 0.5
        channel_of_section: [1, 1, 1, 2, 2]
      load: {kind: disk, material: steel, disk_radius_mm: 6.0, disk_thickness_mm: 0.76}
      damping: {quality_factor: 88.0}

# The simulated bench is not the nominal model above, as in config/pt130.yaml: plant_sim
# runs the axisymmetric solid (flexible disk) with a 3 % spread of the sections' piezo
# coefficient, and the two amplifier channels differ in phase.
/**/plant_sim:
  ros__parameters:
    model:
      method: axisymmetric
      piezo_spread: 0.03
      spread_seed: 0
/**/amplifier:
  ros__parameters:
    phase_mismatch_deg: [0.0, 0.8]
