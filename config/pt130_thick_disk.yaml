# The PT130 with the thick 1.56 mm steel disk of the paper's load-balancing experiment
# (about 1.4 g); the realistic bench as in config/pt130.yaml.
/**:
  ros__parameters:
    scanner:
      name: pt130_thick_disk
      material: PIC151
      tube: {length_mm: 30.0, inner_diameter_mm: 9.0, outer_diameter_mm: 10.0}
      sections: {count: 5, gap_mm: 0.5}
      load: {kind: disk, material: steel, disk_radius_mm: 6.0, disk_thickness_mm: 1.56}
      damping: {quality_factor: 88.0}

# The simulated bench is not the nominal model above, as in config/pt130.yaml: plant_sim
# runs the axisymmetric solid (flexible disk) with a 3 % spread of the sections' piezo
# coefficient, and the amplifier channels differ in phase.
/**/plant_sim:
  ros__parameters:
    model:
      method: axisymmetric
      piezo_spread: 0.03
      spread_seed: 0
/**/amplifier:
  ros__parameters:
    phase_mismatch_deg: [0.0, 0.8, 1.6, 0.4, 1.2]
