# The paper's PT130.20 tube (PIC151): L = 30 mm, d_i = 9 mm, d_o = 10 mm, five 5.6 mm
# sections with 0.5 mm inactive gaps, numbered from the base, and a 0.76 mm steel disk of
# 6 mm radius on the free end. Every node reads the scanner.* parameters from /**.
/**:
  ros__parameters:
    scanner:
      name: pt130
      material: PIC151
      tube:
        length_mm: 30.0
        inner_diameter_mm: 9.0
        outer_diameter_mm: 10.0
      sections:
        count: 5
        gap_mm: 0.5
        z_ranges_mm: []          # [start_1, end_1, ...] from the base; overrides count and gap
        channel_of_section: []   # amplifier channel of each section; empty: one per section
      load:
        kind: disk               # none, mass or disk
        material: steel
        disk_radius_mm: 6.0
        disk_thickness_mm: 0.76
        mass_g: 0.0              # for kind: mass
      damping:
        quality_factor: 88.0     # modal damping ratio 1 / (2 Q)
        modal_damping_ratios: [] # per mode from mode 1; overrides Q where given
      base:
        length_mm: 0.0           # 0: rigid mount
        radius_mm: 8.0
        material: steel

# The simulated bench is not the nominal model above: plant_sim runs the axisymmetric solid
# (flexible disk) with a 3 % spread of the sections' piezo coefficient, and the amplifier
# channels differ in phase. gain_optimizer, `tube-modal optimize` and the report use the
# nominal 1D model; a retune works from the measurement alone.
/**/plant_sim:
  ros__parameters:
    model:
      method: axisymmetric
      piezo_spread: 0.03
      spread_seed: 0
/**/amplifier:
  ros__parameters:
    phase_mismatch_deg: [0.0, 0.8, 1.6, 0.4, 1.2]
