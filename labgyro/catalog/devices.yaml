# Device catalog: the dies of the thesis (reference/thesis-fm-mems-gyroscopes.md).
# Every value carries its source. Where the thesis is inconsistent, the consistent value is the
# default and the other is kept under `alternatives` with the reason (see thesis-notes.md):
# `rejected:` when the alternative is judged wrong, `note:` when it is kept open. A `flag:` on a
# value, or an entry of a device's `flags:` list, records a doubt about the default itself.
# Units are in the key names (SI unless named otherwise). A value of null means "not given by
# the thesis"; the node then says so in `note`.
#
# Ids are `<family>-<first thesis device number>`; `thesis_devices` lists the twin dies that
# Appendix D describes with one table (14 designs on the 4 mm x 4 mm die, Section 5).
# Appendix G, which the text cites for "the other designs", is not in the thesis: Appendix D is
# that summary.
schema: 1
devices:
  cantilever-1:
    thesis_device: 1
    thesis_devices: [1, 12]
    family: cantilever
    description: Free-end cantilever beam with a rigid tip plate (devices 1 and 12)
    geometry:
      beam_length_m: {value: 427.5e-6, source: "Table 3.2 / Appendix D"}
      beam_width_m: {value: 29.5e-6, source: "Table 3.2 / Appendix D"}
      thickness_m: {value: 30.0e-6, source: "Table 3.2 / Appendix D"}
      gap_m: {value: 2.0e-6, source: "Table 3.2 / Appendix D"}
      plate_length_m: {value: 218.0e-6, source: "Table 3.2 / Appendix D"}
      plate_width_m: {value: 194.0e-6, source: "Table 3.2 / Appendix D"}
      tip_offset_m: {value: 109.0e-6, source: "Table 3.2 / Appendix D (beam tip to plate centre)"}
      tip_mass_kg: {value: 2.97e-9, source: "Table 3.2 (2.97e-6 g)"}
    modes:
      drive:
        axis: z
        f0_hz: {value: 40189.0, source: "Table 5.2 / Appendix D, measured"}
        f0_design_hz: {rom: 40800.0, fea: 40400.0, source: "Table 5.2 / Appendix D / Section 5.2.1"}
        q_initial: {value: 1850.0, source: "Table 5.2 (~1850)"}
        q_aged: {value: 14.7, source: "Table 6.4 at 22 degC"}
        parasitic_capacitance_f: {value: 3.5e-12, source: "Table 5.2 / Appendix D, drive column"}
      sense:
        axis: x
        f0_hz:
          value: 40198.0
          source: "Section 5.2.1 text (40.198 kHz)"
          alternatives:
            - value: 41191.0
              source: "Table 5.2 / Appendix D"
              rejected: "same digits as the pull-in cell slip; 1 kHz mismatch is not an FM-matched device"
        f0_design_hz:
          rom: 40800.0
          fea: 40400.0
          source: "Table 5.2 / Appendix D"
          note: >-
            Section 3.6.1 assigns 40.4 kHz to the drive and 40.8 kHz to the sense mode (FEA);
            the tables give 40.8/40.4 kHz as ROM/FEA for both columns. Kept as the tables say.
        q_initial: {value: 1800.0, source: "Table 5.2 (~1800)"}
        q_aged: {value: 14.7, source: "Table 6.4 (drive value, sense not given)"}
        parasitic_capacitance_f: {value: 3.5e-12, source: "Table 5.2 / Appendix D, sense column"}
    parasitic_capacitance_f: {value: 3.5e-12, source: "Table 5.2 (measured at the port, 1w current)"}
    pull_in_v:
      value: 45.0
      source: "Table 5.2, drive, measured"
      measured: 45.0
      rom: 45.25
      fea: 45.2
      alternatives:
        - value: 45.295
          source: "Section 3.3.1 (ROM, Fig. 3.8) and Section 3.6.1 (FEA, Fig. 3.15) text"
          note: "the text quotes 45.295 V for both ROM and FEA; the tables round to 45.25/45.2 V"
        - value: 45.61
          source: "Section 3.3.1 (ROM, sense direction, Fig. 3.9)"
          note: "sense-direction ROM pull-in; the tables give 45.25/45.2 V for both columns"
        - value: 41.191
          source: "Table 5.2, sense column, measured"
          rejected: "copy of the 41.191 kHz frequency cell; Appendix D gives '-' (not measured)"
    test:
      drive_vpp: {value: 15.0, source: "Table 5.2"}
      sweep_hz: {value: [38000.0, 42000.0], source: "Table 5.2"}
    design:
      youngs_modulus_pa:
        value: 169.0e9
        source: "not given by the thesis (symbol list only); <110> Si, Hopcroft et al., JMEMS 19(2) 2010"
      density_kg_per_m3: {value: 2330.0, source: "single-crystal silicon"}
      shear_modulus_pa: {value: 79.6e9, source: "c44 of Si (Hopcroft et al. 2010); torsion of crab legs only"}
      geometry_consistent:
        value: true
        source: "thesis-notes.md: the beam-plus-plate model gives about 42/41 kHz (ROM 40.8 kHz)"
    gyro:
      angular_gain:
        value: 1.0
        source: >-
          Thesis 5.3: 4.2 Hz shift per mode at 1500 deg/s = k/360 Hz per deg/s with k = 1
          (4.17 Hz); analysis.md (FM readout). Identical z/x mode shapes give k = 1 exactly.
      quadrature_coupling:
        value: 0.0
        source: "not reported (thesis 2.3 defines k_xz, k_zx without values); 0 = ideal die"
      centrifugal_factor:
        value: 1.0
        source: "thesis 3.3 (equation of motion after eq. 3.38, and eq. 3.59): the rotating-frame -Omega^2 delta terms enter with unit coefficient"
    noise:
      source: "Thesis 5.5, Allan deviation of a 3-hour frequency record (Fig. 5.30)"
      bias_instability_deg_per_h: {value: 30.0, source: "Section 5.5 (Allan low point)"}
      bias_instability_tau_s: {value: 100.0, source: "Section 5.5 (averaging time of the low point)"}
      operating_drive_v_peak:
        value: 2.0
        source: >-
          labgyro noise budget (docs/physics.md): pure AC at f0/2, 3w detection, 1 MV/A; the
          smallest round drive whose readout white FM leaves room for the 30 deg/h at 100 s
          (0.27 gap of motion); the thesis's 15 Vpp / 10 Vpk would be contact at Q 1850
      angle_random_walk_max_deg_per_sqrt_h:
        value: 3.32
        source: >-
          derived: the white-noise line cannot exceed the Allan minimum at tau_BI,
          N <= 0.664 B sqrt(tau_BI) = 0.664 x 30 deg/h x 10 s^0.5 = 3.32 deg/sqrt(h)
      angle_random_walk_deg_per_sqrt_h:
        value: null
        source: "Section 5.5"
        note: "not determined by the curve's features; any N up to the bound above fits them"
        alternatives:
          - value: 0.24
            source: "Section 5.5 ('0.24 deg/h/sqrt(Hz)')"
            rejected: >-
              cannot hold on the same Allan curve as B = 30 deg/h at 100 s: N = 0.24 deg/sqrt(h)
              gives 1.44 deg/h at 100 s and meets the 19.9 deg/h floor (0.664 B) at 0.5 s,
              so the -1/2 slope could not be seen out to the 100 s low point (thesis-notes.md)
    thermal:
      source: "Table 6.4 (called Table 5.4 in the text), hot plate 22-110 degC, 25 min dwell"
      drive_v_peak: 10.0
      q_state: aged
      reference_temp_c: 22.0
      temp_c: [22, 30, 40, 50, 60, 70, 80, 90, 100, 110]
      f_hz: [40195.437, 40194.892, 40194.375, 40193.863, 40193.258,
             40192.713, 40191.461, 40190.955, 40190.276, 40189.954]
      q: [14.7, 14.7, 14.6, 14.6, 14.5, 14.4, 14.3, 14.2, 14.0, 13.9]
      notes:
        - "measured with a 10 V peak pure-AC drive (5th-order polynomial peak fit), on the aged die (Q 14.7)"
        - "f at 22 degC (40195.437 Hz) is 6.4 Hz above Table 5.2 (40189 Hz, 15 Vpp, new die): use the ratios"
    flags:
      - about: "geometry: Table 3.2 mass per unit length"
        reason: >-
          Table 3.2 gives m = 1.803e-11 g/um; 29.5 x 30 um of silicon is 2.06e-9 g/um
          (2.06e-6 kg/m); the design model uses rho w t
      - about: "thesis numbering"
        reason: "the text cites 'Table 3.1' for the cantilever parameters; the table is labelled 3.2 (as is the crab-leg table)"
      - about: "pull_in_v: ROM static deflection"
        reason: >-
          Section 3.3.1 quotes 'a maximum deflection of 0.2837 nm' at pull-in; a 2 um gap pulls in
          near g/3 = 0.67 um (0.31 g with the plate tilt): the value reads as normalised (0.28 g)
      - about: "pull_in_v vs geometry"
        reason: >-
          with the full plate (218 x 194 um) as the bottom electrode over 2 um, the geometric
          stiffness (220 N/m at the plate centre) pulls in at 37.3 V (36.4 V with the plate tilt),
          not 45 V: the thesis's ROM uses an unstated effective electrode area A_d (about 0.68 of the
          plate reproduces 45.25 V; docs/decisions.md uses 0.63 with the modal-mass stiffness)

  crab-leg-2:
    thesis_device: 2
    thesis_devices: [2, 5, 8, 11]
    family: crab-leg
    description: Crab-leg suspension with comb fingers (devices 2, 5, 8 and 11)
    geometry:
      beam_length_m: {value: 468.0e-6, source: "Table 3.2 (crab leg) / Appendix D, L1"}
      beam2_length_m: {value: 120.0e-6, source: "Table 3.2 (crab leg) / Appendix D, L2"}
      beam_width_m:
        value: 10.0e-6
        source: "Appendix D"
        alternatives:
          - value: 3.5e-6
            source: "Table 3.2 (crab leg)"
            rejected: "Appendix D is the later table; kept for the design model comparison"
      thickness_m: {value: 30.0e-6, source: "Table 3.2 / Appendix D"}
      gap_m: {value: 2.0e-6, source: "Table 3.2 / Appendix D"}
      plate_length_m: {value: 290.0e-6, source: "Table 3.2 / Appendix D"}
      plate_width_m: {value: 290.0e-6, source: "Table 3.2 / Appendix D"}
      tip_mass_kg: {value: 5.88e-9, source: "Table 3.2 (5.88e-6 g)"}
    modes:
      drive:
        axis: z
        f0_hz:
          value: 17283.0
          source: "Table 6.2 / Appendix D, measured"
          alternatives:
            - {value: 17293.0, source: "Section 5.2.2 text", note: "also the 22 degC value of Table 6.4 (17293.882 Hz)"}
        f0_design_hz: {fea: 19824.0, source: "Table 6.2 / Appendix D (Section 3.6.2: 19.8 kHz)"}
        q_initial: {value: 3000.0, source: "Table 6.2 (~3000)"}
        q_aged: {value: 315.6, source: "Table 6.4 at 22 degC (text: fell to 313)"}
        parasitic_capacitance_f: {value: 5.6e-12, source: "Table 6.2 / Appendix D, drive column"}
      sense:
        axis: x
        f0_hz:
          value: 17271.0
          source: "Table 6.2 / Appendix D, measured"
          alternatives:
            - {value: 17262.0, source: "Section 5.2.2 text", note: "the text says 'in between 17.262 kHz'; the table is the summary of record"}
        f0_design_hz: {fea: 20117.0, source: "Table 6.2 / Appendix D (Section 3.6.2: 20.1 kHz)"}
        q_initial: {value: 3000.0, source: "Table 6.2 (~3000)"}
        q_aged: {value: 315.6, source: "Table 6.4 (drive value, sense not given)"}
        parasitic_capacitance_f: {value: 5.6e-12, source: "Table 6.2 / Appendix D, sense column"}
    parasitic_capacitance_f: {value: 5.6e-12, source: "Table 6.2 (measured at the port, 1w current)"}
    pull_in_v:
      value: 15.0
      source: "Table 6.2, FEA (no measured value)"
      fea: 15.0
      flag: >-
        not a pull-in: both axes are comb drives (electrodes below), whose force does not
        depend on the position; Section 3.6.2's FEA shows 28 nm (1.4 % of the gap) at these
        15 V. Kept as the die's voltage limit (the highest voltage the thesis analysed; the
        interlock allows 80 % of it, 12 V, above the thesis's 10 V pk drive)
    electrodes:
      bottom:
        law: comb
        source: >-
          Section 2.4 (Fig. 2.10: comb fingers acting perpendicular to the plane), Section 5.1
          (Fig. 5.2, comb drive and sense electrodes; mask 37 thins the comb teeth), Section
          5.2.2 (both modes characterized "using the comb finger drive and sense electrodes")
        dcdx_f_per_m:
          value: 2.27e-8
          source: >-
            derived from Section 3.6.2's FEA: 28 nm static deflection at 15 V on the FEA
            model's stiffness k = M (2 pi 19.824 kHz)^2 = 91.2 N/m (Table 3.2 mass 5.88e-6 g):
            dC/dz = 2 k x / V^2 = 2.27e-8 F/m (the measured die, k = 69.3 N/m, deflects 36.8 nm)
        travel_m:
          value: 15.0e-6
          source: >-
            not given by the thesis: the comb's linear range taken as half the 30 um finger
            height (Table 3.2 thickness); the thesis's 10 Vpp at Q 3000 moves 6.1 um
      side:
        law: comb
        source: "Section 2.2 ('a comb drive ... for sensing and driving'), Section 5.2.2, Fig. 5.2"
        dcdx_f_per_m:
          value: 2.27e-8
          source: >-
            not given by the thesis for the sense comb: taken equal to the drive comb's (one
            comb design, Fig. 5.2; the suspension has equal compliance in both directions, 3.6.2)
        travel_m:
          value: 15.0e-6
          source: "not given by the thesis: as the drive comb"
    test:
      drive_vpp: {value: 10.0, source: "Table 6.2"}
      sweep_hz: {value: [16000.0, 18000.0], source: "Table 6.2"}
    design:
      youngs_modulus_pa:
        value: 169.0e9
        source: "not given by the thesis; <110> Si, Hopcroft et al., JMEMS 19(2) 2010"
      density_kg_per_m3: {value: 2330.0, source: "single-crystal silicon"}
      shear_modulus_pa: {value: 79.6e9, source: "c44 of Si (Hopcroft et al. 2010)"}
      geometry_consistent:
        value: false
        source: "design model (labgyro/catalog/_design.py)"
        flag: >-
          FEA 19.8/20.1 kHz vs measured 17.28/17.27 kHz (15 % apart); the beam width is 10 um in
          Appendix D and 3.5 um in Table 3.2; a two-segment crab leg of 10 x 30 um section is 3.7x
          stiffer out of plane than in plane (design model 49.0 kHz z vs 25.5 kHz x), and with
          3.5 um the in-plane mode falls to 5.5 kHz: the near-matched FEA modes need more than
          the tabulated L1/L2/w (comb fingers, layout of Fig. 3.20, not available)
    gyro:
      angular_gain:
        value: 1.0
        source: >-
          assumed as for device 1: thesis 5.3 rate-tested both designs but quotes the shift
          (4.2 Hz per mode at 1500 deg/s, k = 1) for the cantilever only
      quadrature_coupling:
        value: 0.0
        source: >-
          not reported; thesis 5.2.2 observes cross-coupling between the crab-leg modes in the
          drive response (no value): 0 = ideal die
      centrifugal_factor:
        value: 1.0
        source: "rotating-frame -Omega^2 terms with unit coefficient (thesis 3.2, point-mass limit)"
    noise:
      source: "Thesis 5.5, Allan deviation of a 3-hour frequency record (Fig. 5.31)"
      bias_instability_deg_per_h: {value: 69.0, source: "Section 5.5 (Allan low point)"}
      bias_instability_tau_s: {value: 27.0, source: "Section 5.5 (averaging time of the low point)"}
      operating_drive_v_peak:
        value: 5.0
        source: >-
          Table 6.2's 10 Vpp pure AC (5 V peak) at f0/2, 3w detection, 1 MV/A: with the comb
          drive 6.1 um of motion at Q 3000, inside the comb's travel (docs/physics.md, the
          crab leg's actuation)
      angle_random_walk_max_deg_per_sqrt_h:
        value: 3.97
        source: >-
          derived: N <= 0.664 B sqrt(tau_BI) = 0.664 x 69 deg/h x 27^0.5 s^0.5 = 3.97 deg/sqrt(h)
      angle_random_walk_deg_per_sqrt_h:
        value: null
        source: "Section 5.5"
        note: "not determined by the curve's features; any N up to the bound above fits them"
        alternatives:
          - value: 1.25
            source: "Section 5.5 ('1.25 deg/h/sqrt(Hz)')"
            rejected: >-
              cannot hold on the same Allan curve as B = 69 deg/h at 27 s: N = 1.25 deg/sqrt(h)
              gives 14.4 deg/h at 27 s and meets the 45.8 deg/h floor (0.664 B) at 2.7 s
              (thesis-notes.md)
    thermal:
      source: "Table 6.4 (called Table 5.4 in the text), hot plate 22-110 degC, 25 min dwell"
      drive_v_peak: 10.0
      q_state: aged
      reference_temp_c: 22.0
      temp_c: [22, 30, 40, 50, 60, 70, 80, 90, 100, 110]
      f_hz: [17293.882, 17292.931, 17292.228, 17291.738, 17290.654,
             17288.027, 17286.781, 17285.354, 17284.479, 17283.846]
      q: [315.6, 315.0, 314.2, 313.5, 311.8, 310.6, 310.2, 309.7, 308.8, 307.2]
      notes:
        - "measured with a 10 V peak pure-AC drive (5th-order polynomial peak fit), on the aged die (Q 315.6)"
        - "f at 22 degC (17293.882 Hz) is 10.9 Hz above Table 6.2 (17283 Hz): use the ratios"
        - "the text says the crab-leg frequency increased with temperature; the table (used) decreases, -6.6 ppm/degC"
    flags:
      - about: "pull_in_v vs modes"
        reason: >-
          the FEA pull-in (15 V) fits the full plate (290 x 290 um) over 2 um with k = M w^2 of the
          measured/FEA frequency (14.9/17.0 V); the crab-leg geometry's own out-of-plane stiffness
          would give about 44 V (design model)

  cantilever-3:
    thesis_device: 3
    thesis_devices: [3, 10]
    family: cantilever
    description: Cantilever beam with a rigid tip plate, device 1 geometry with a 388 um beam (devices 3 and 10)
    geometry:
      beam_length_m: {value: 388.0e-6, source: "Appendix D (Section 5.2.1: 388 um)"}
      beam_width_m: {value: 29.5e-6, source: "Appendix D"}
      thickness_m: {value: 30.0e-6, source: "Appendix D"}
      gap_m: {value: 2.0e-6, source: "Appendix D"}
      plate_length_m: {value: 218.0e-6, source: "Appendix D"}
      plate_width_m: {value: 194.0e-6, source: "Appendix D"}
      tip_offset_m: {value: 109.0e-6, source: "Appendix D (beam tip to plate centre)"}
      tip_mass_kg: {value: 2.97e-9, source: "Appendix D (2.97e-6 g)"}
    modes:
      drive:
        axis: z
        f0_hz:
          value: 46320.0
          source: "Appendix D, measured"
          alternatives:
            - value: 45050.0
              source: "Section 5.2.1 text (zicontrol screenshot of device #3, Fig. 5.21)"
              note: >-
                2.7 % below the table; may be the twin die (10) or a later measurement. The
                table value is kept: it is the summary of record and 0.7 % from the ROM (46.01 kHz)
        f0_design_hz: {rom: 46010.0, fea: 46200.0, source: "Appendix D"}
        q_initial: {value: 1842.0, source: "Appendix D (~1842)"}
        q_aged: {value: null, source: "Appendix D", note: "not given: the thesis reports the aged Q for devices 1 and 2 only"}
        parasitic_capacitance_f: {value: 3.2e-12, source: "Appendix D, drive column"}
      sense:
        axis: x
        f0_hz:
          value: 46320.0
          source: "Appendix D, measured"
          flag: "same value as the drive mode to the 10 Hz resolution of the table: the mismatch is not known"
        f0_design_hz: {rom: 46010.0, fea: 46120.0, source: "Appendix D (FEA 46.12 kHz sense vs 46.2 kHz drive)"}
        q_initial: {value: 1842.0, source: "Appendix D (~1842)"}
        q_aged: {value: null, source: "Appendix D", note: "not given: the thesis reports the aged Q for devices 1 and 2 only"}
        parasitic_capacitance_f: {value: 3.4e-12, source: "Appendix D, sense column"}
    parasitic_capacitance_f: {value: 3.2e-12, source: "Appendix D, drive column (bottom-electrode port)"}
    pull_in_v:
      value: 52.63
      source: "Appendix D, ROM/FEA column (one value; no measured value)"
      rom: 52.63
    test:
      drive_vpp: {value: 15.0, source: "Appendix D"}
      sweep_hz: {value: [40000.0, 50000.0], source: "Appendix D"}
    design:
      youngs_modulus_pa: {value: 169.0e9, source: "not given by the thesis; <110> Si, Hopcroft et al. 2010"}
      density_kg_per_m3: {value: 2330.0, source: "single-crystal silicon"}
      shear_modulus_pa: {value: 79.6e9, source: "c44 of Si (Hopcroft et al. 2010)"}
      geometry_consistent:
        value: true
        source: "thesis-notes.md: the beam-plus-plate model gives about 47/46 kHz (ROM 46.01 kHz)"
    gyro:
      angular_gain: {value: 1.0, source: "not rate-tested; k = 1 as device 1 (thesis 5.3), identical z/x mode shapes"}
      quadrature_coupling: {value: 0.0, source: "not reported; 0 = ideal die"}
      centrifugal_factor: {value: 1.0, source: "rotating-frame -Omega^2 terms with unit coefficient (thesis 3.2)"}
    flags:
      - about: "modes: Section 5.2 claim"
        reason: >-
          Section 5.2.1 says the other cantilevers match their design values within 0.1 %;
          Appendix D gives 46.32 vs 46.01 kHz (0.7 %) here and 44.65 vs 44.37 kHz (0.6 %) for device 4

  cantilever-4:
    thesis_device: 4
    thesis_devices: [4, 9]
    family: cantilever
    description: Cantilever beam with a rigid tip plate, 400 um beam (devices 4 and 9)
    geometry:
      beam_length_m: {value: 400.0e-6, source: "Appendix D"}
      beam_width_m: {value: 29.5e-6, source: "Appendix D"}
      thickness_m: {value: 30.0e-6, source: "Appendix D"}
      gap_m: {value: 2.0e-6, source: "Appendix D"}
      plate_length_m:
        value: 230.0e-6
        source: "Appendix D"
        flag: "inconsistent with the tip mass and offset (see plate_width_m)"
        alternatives:
          - value: 218.0e-6
            source: "device 1's plate (inferred)"
            note: >-
              a 218 um plate makes tip_offset (109 um = Lp/2) and tip_mass (2.97e-6 g) consistent;
              those two reproduce the ROM/FEA and measured frequencies, the 230 x 215 um plate does not
      plate_width_m:
        value: 215.0e-6
        source: "Appendix D"
        flag: >-
          a solid 230 x 215 x 30 um plate weighs 3.46e-6 g (catalog 2.97e-6 g) and its centre is
          115 um from the beam tip (catalog 109 um): both catalog values are device 1's
        alternatives:
          - value: 194.0e-6
            source: "device 1's plate (inferred)"
            note: "see plate_length_m; also brings the ROM pull-in ratio to device 3 within 1 % (design model)"
      tip_offset_m:
        value: 109.0e-6
        source: "Appendix D (beam tip to plate)"
        alternatives:
          - value: 115.0e-6
            source: "derived: half the 230 um plate length (beam attached at the plate edge, as devices 1, 3, 6)"
            note: >-
              kept as the alternative: with 115 um and the plate mass the model gives 41.5/40.3 kHz,
              6-9 % below the ROM 44.37 kHz; the tabulated 109 um and 2.97e-6 g give 45.4/44.0 kHz
      tip_mass_kg:
        value: 2.97e-9
        source: "Appendix D (2.97e-6 g)"
        alternatives:
          - value: 3.457e-9
            source: "derived: 2330 kg/m3 x 230 x 215 x 30 um"
            note: "see tip_offset_m: the tabulated mass is the one the ROM/FEA and the measurement agree with"
    modes:
      drive:
        axis: z
        f0_hz: {value: 44648.0, source: "Appendix D, measured"}
        f0_design_hz: {rom: 44370.0, fea: 44240.0, source: "Appendix D"}
        q_initial: {value: 1665.0, source: "Appendix D (~1665)"}
        q_aged: {value: null, source: "Appendix D", note: "not given: the thesis reports the aged Q for devices 1 and 2 only"}
        parasitic_capacitance_f: {value: 3.7e-12, source: "Appendix D, drive column"}
      sense:
        axis: x
        f0_hz: {value: 44652.0, source: "Appendix D, measured"}
        f0_design_hz: {rom: 44370.0, fea: 44240.0, source: "Appendix D"}
        q_initial: {value: 1665.0, source: "Appendix D (~1665)"}
        q_aged: {value: null, source: "Appendix D", note: "not given: the thesis reports the aged Q for devices 1 and 2 only"}
        parasitic_capacitance_f: {value: 3.8e-12, source: "Appendix D, sense column"}
    parasitic_capacitance_f: {value: 3.7e-12, source: "Appendix D, drive column (bottom-electrode port)"}
    pull_in_v:
      value: 50.4
      source: "Appendix D, ROM (the lower of ROM/FEA; no measured value)"
      rom: 50.4
      fea: 51.2
    test:
      drive_vpp: {value: 15.0, source: "Appendix D"}
      sweep_hz:
        value: [40000.0, 50000.0]
        source: "Appendix D, device 3/10 range (the sweep used for the neighbouring 46 kHz design)"
        alternatives:
          - value: [38000.0, 42000.0]
            source: "Appendix D, device 4/9"
            rejected: "does not contain the measured 44.648/44.652 kHz resonances (copied from device 1)"
    design:
      youngs_modulus_pa: {value: 169.0e9, source: "not given by the thesis; <110> Si, Hopcroft et al. 2010"}
      density_kg_per_m3: {value: 2330.0, source: "single-crystal silicon"}
      shear_modulus_pa: {value: 79.6e9, source: "c44 of Si (Hopcroft et al. 2010)"}
      geometry_consistent:
        value: true
        source: "design model: 45.4/44.0 kHz with the tabulated tip mass and offset (ROM 44.37, measured 44.65 kHz)"
        flag: "only with the tabulated tip mass and offset; the tabulated plate size is inconsistent with both"
    gyro:
      angular_gain: {value: 1.0, source: "not rate-tested; k = 1 as device 1 (thesis 5.3), identical z/x mode shapes"}
      quadrature_coupling: {value: 0.0, source: "not reported; 0 = ideal die"}
      centrifugal_factor: {value: 1.0, source: "rotating-frame -Omega^2 terms with unit coefficient (thesis 3.2)"}

  cantilever-6:
    thesis_device: 6
    thesis_devices: [6, 7]
    family: cantilever
    description: Cantilever beam with a rigid tip plate, 621 um beam as tabulated (devices 6 and 7)
    geometry:
      beam_length_m:
        value: 621.0e-6
        source: "Appendix D"
        flag: >-
          does not fit the measured 37.53 kHz: the beam-plus-plate model gives 24.5/23.9 kHz
          (thesis-notes.md: about 24 kHz); the measured frequency fits a 430-440 um beam, and so does
          the ROM pull-in (40.26 V) scaled from device 1
      beam_width_m: {value: 29.5e-6, source: "Appendix D"}
      thickness_m: {value: 30.0e-6, source: "Appendix D"}
      gap_m: {value: 2.0e-6, source: "Appendix D"}
      plate_length_m: {value: 239.5e-6, source: "Appendix D"}
      plate_width_m: {value: 196.0e-6, source: "Appendix D"}
      tip_offset_m: {value: 119.75e-6, source: "Appendix D (beam tip to plate centre = Lp/2)"}
      tip_mass_kg: {value: 3.28e-9, source: "Appendix D (3.28e-6 g; 239.5 x 196 x 30 um solid plate: 3.28e-6 g)"}
    modes:
      drive:
        axis: z
        f0_hz:
          value: 37530.0
          source: "Appendix D, measured"
          flag: "catalogued as measured; the tabulated geometry predicts about 24.5 kHz (design model)"
        f0_design_hz: {source: "Appendix D ('-': no ROM/FEA frequency)"}
        q_initial:
          value: 1850.0
          source: "Appendix D (~1850)"
          flag: "identical to device 1's ~1850/~1800 pair: possibly copied"
        q_aged: {value: null, source: "Appendix D", note: "not given: the thesis reports the aged Q for devices 1 and 2 only"}
        parasitic_capacitance_f: {value: 4.2e-12, source: "Appendix D, drive column"}
      sense:
        axis: x
        f0_hz:
          value: 37530.0
          source: "Appendix D, measured"
          flag: "same value as the drive mode to the 10 Hz resolution of the table; geometry predicts about 23.9 kHz"
        f0_design_hz: {source: "Appendix D ('-': no ROM/FEA frequency)"}
        q_initial:
          value: 1800.0
          source: "Appendix D (~1800)"
          flag: "identical to device 1's ~1850/~1800 pair: possibly copied"
        q_aged: {value: null, source: "Appendix D", note: "not given: the thesis reports the aged Q for devices 1 and 2 only"}
        parasitic_capacitance_f: {value: 4.0e-12, source: "Appendix D, sense column"}
    parasitic_capacitance_f: {value: 4.2e-12, source: "Appendix D, drive column (bottom-electrode port)"}
    pull_in_v:
      value: 40.26
      source: "Appendix D, ROM/FEA column (one value; no measured value)"
      rom: 40.26
      flag: >-
        consistent with the measured frequency, not with the 621 um beam: with the tabulated
        geometry the full-plate pull-in is 21.8 V (26 V after device 1's ROM calibration), so the
        interlock limit rests on a value the geometry does not support
    test:
      drive_vpp: {value: 15.0, source: "Appendix D"}
      sweep_hz: {value: [35000.0, 40000.0], source: "Appendix D"}
    design:
      youngs_modulus_pa: {value: 169.0e9, source: "not given by the thesis; <110> Si, Hopcroft et al. 2010"}
      density_kg_per_m3: {value: 2330.0, source: "single-crystal silicon"}
      shear_modulus_pa: {value: 79.6e9, source: "c44 of Si (Hopcroft et al. 2010)"}
      geometry_consistent:
        value: false
        source: "thesis-notes.md (about 24 kHz vs measured 37.5 kHz); design model 24.5/23.9 kHz"
    gyro:
      angular_gain: {value: 1.0, source: "not rate-tested; k = 1 as device 1 (thesis 5.3), identical z/x mode shapes"}
      quadrature_coupling: {value: 0.0, source: "not reported; 0 = ideal die"}
      centrifugal_factor: {value: 1.0, source: "rotating-frame -Omega^2 terms with unit coefficient (thesis 3.2)"}

  cantilever-13:
    thesis_device: 13
    thesis_devices: [13, 14]
    family: cantilever
    description: Cantilever beam with a rigid tip plate, 517 um beam as tabulated (devices 13 and 14)
    geometry:
      beam_length_m:
        value: 517.0e-6
        source: "Appendix D"
        flag: >-
          does not fit the measured 39.73 kHz: the beam-plus-plate model gives 30.6/29.3 kHz
          (thesis-notes.md: about 30 kHz); the measured frequency fits a 400-416 um beam, and so does
          the ROM pull-in (42.34 V) scaled from device 1
      beam_width_m: {value: 29.0e-6, source: "Appendix D (29 um; every other cantilever 29.5 um)"}
      thickness_m: {value: 30.0e-6, source: "Appendix D"}
      gap_m: {value: 2.0e-6, source: "Appendix D"}
      plate_length_m: {value: 250.0e-6, source: "Appendix D"}
      plate_width_m: {value: 200.0e-6, source: "Appendix D"}
      tip_offset_m:
        value: 119.75e-6
        source: "Appendix D (beam tip to plate centre)"
        alternatives:
          - value: 125.0e-6
            source: "derived: half the 250 um plate length (beam attached at the plate edge)"
            note: "the tabulated 119.75 um is device 6's (Lp/2 of its 239.5 um plate): likely copied"
      tip_mass_kg:
        value: 3.28e-9
        source: "Appendix D (3.28e-6 g)"
        alternatives:
          - value: 3.495e-9
            source: "derived: 2330 kg/m3 x 250 x 200 x 30 um"
            note: "the tabulated 3.28e-6 g is device 6's: likely copied; neither value fits the measured frequency"
    modes:
      drive:
        axis: z
        f0_hz:
          value: 39730.0
          source: "Appendix D, measured"
          flag: "catalogued as measured; the tabulated geometry predicts about 30.6 kHz (design model)"
        f0_design_hz: {source: "Appendix D ('-': no ROM/FEA frequency)"}
        q_initial: {value: 1850.0, source: "Appendix D (~1850)"}
        q_aged: {value: null, source: "Appendix D", note: "not given: the thesis reports the aged Q for devices 1 and 2 only"}
        parasitic_capacitance_f: {value: 3.82e-12, source: "Appendix D, drive column"}
      sense:
        axis: x
        f0_hz:
          value: 39730.0
          source: "Appendix D, measured"
          flag: "same value as the drive mode to the 10 Hz resolution of the table; geometry predicts about 29.3 kHz"
        f0_design_hz: {source: "Appendix D ('-': no ROM/FEA frequency)"}
        q_initial: {value: 1850.0, source: "Appendix D (~1850)"}
        q_aged: {value: null, source: "Appendix D", note: "not given: the thesis reports the aged Q for devices 1 and 2 only"}
        parasitic_capacitance_f: {value: 3.75e-12, source: "Appendix D, sense column"}
    parasitic_capacitance_f: {value: 3.82e-12, source: "Appendix D, drive column (bottom-electrode port)"}
    pull_in_v:
      value: 42.34
      source: "Appendix D, ROM/FEA column (one value; no measured value)"
      rom: 42.34
      flag: >-
        consistent with the measured frequency, not with the 517 um beam: with the tabulated
        geometry the full-plate pull-in is 26.3 V (32 V after device 1's ROM calibration)
    test:
      drive_vpp: {value: 15.0, source: "Appendix D"}
      sweep_hz: {value: [38000.0, 42000.0], source: "Appendix D"}
    design:
      youngs_modulus_pa: {value: 169.0e9, source: "not given by the thesis; <110> Si, Hopcroft et al. 2010"}
      density_kg_per_m3: {value: 2330.0, source: "single-crystal silicon"}
      shear_modulus_pa: {value: 79.6e9, source: "c44 of Si (Hopcroft et al. 2010)"}
      geometry_consistent:
        value: false
        source: "thesis-notes.md (about 30 kHz vs measured 39.7 kHz); design model 30.6/29.3 kHz"
    gyro:
      angular_gain: {value: 1.0, source: "not rate-tested; k = 1 as device 1 (thesis 5.3), identical z/x mode shapes"}
      quadrature_coupling: {value: 0.0, source: "not reported; 0 = ideal die"}
      centrifugal_factor: {value: 1.0, source: "rotating-frame -Omega^2 terms with unit coefficient (thesis 3.2)"}
