# labgyro station file: one bench, its instruments, their links and their limits.
#
# The whole file is validated before anything connects; every error names this file,
# the dotted key (e.g. instruments.hf2li.port, wiring[0].drive_output) and the reason.
# Unknown or misspelt keys are errors. Units are in the key names (_s, _v, _v_per_v).
# Only plain YAML is accepted: no tags (!!python/...), no duplicate keys.
#
# Channel numbers are 0-based indices, as in the HF2 node tree (sigouts/0, sigouts/1,
# zctrls/0, ...): index 0 is the front-panel connector labelled "1", index 1 is "2".
#
# This example: bench B203. The HF2LI data server runs on the lab PC at 192.168.1.20;
# HF2 signal output 1 drives a Tabor 9400 (gain 50 V/V, 200 V max) whose output goes to
# the drive electrode of the die; the sense electrode goes through the HF2TA (on ZCtrl 0,
# channel 0) into HF2 signal input 0.

# Station name (required, non-empty). Recorded in every run file.
name: lab-b203

instruments:
  # Zurich Instruments HF2LI lock-in amplifier (required).
  hf2li:
    # Host of the HF2 data server (ziServer): hostname, IPv4 or IPv6 address.
    # Bare host only: no "http://", no ":port", no path, no spaces. Required.
    host: 192.168.1.20
    # Data server port, 1..65535. Default 8005 (the HF2 data server's port).
    port: 8005
    # Device serial as printed on the rear panel / shown by ziControl: "dev" + digits.
    # Case does not matter (DEV1234 is stored as dev1234). Required.
    serial: dev1234
    # How the HF2LI is connected to the data server's PC: USB or 1GbE. Default USB.
    interface: USB
    # Instrument options the procedures need; checked against the device on connect.
    # Default [PLL, PID] (phase-locked loop for drive tracking, PID for amplitude control).
    options: [PLL, PID]
    # ZCtrl port (0 or 1) the HF2TA current amplifier is plugged into, or null if the
    # bench has no HF2TA (then sense electrodes go straight into the HF2 inputs). Default 0.
    hf2ta_zctrl: 0
    # Timeout of one data server request, seconds (> 0). Default 10.0.
    timeout_s: 10.0

  # Tabor 9400 high-voltage amplifier (optional; omit the section if there is none).
  # A passive stage with no remote link: labgyro only uses its gain and output limit to
  # compute and cap the voltage that reaches the die.
  tabor:
    # Voltage gain set on the front panel, V/V (> 0).
    gain_v_per_v: 50.0
    # Largest peak output magnitude allowed at the Tabor output, volts (> 0).
    # With a gain of 50 this caps HF2 signal output 1 at 4 V peak.
    max_output_v: 200.0
    # HF2 signal outputs (0 or 1) that feed the Tabor input. At least one, no repeats.
    # A die driven from one of these outputs sees gain_v_per_v times the HF2 output
    # voltage; a die on any other output is driven by the HF2 directly.
    hf2_outputs: [1]

  # Aerotech Soloist HLe controller of the ARMS-200 rate table (optional). ASCII command
  # interface over TCP (host + port) or RS-232 (serial_url: /dev/ttyS0, socket://...).
  soloist:
    host: 192.168.1.21
    port: 8000
    timeout_s: 2.0
    # Limits enforced by the driver before any command is sent (the ARMS-200 has no public
    # datasheet; the thesis ran 0-1500 deg/s).
    max_rate_dps: 1500.0
    max_accel_dps2: 1000.0
    # Ramp rate used for every move and for the safe-state deceleration (<= max).
    accel_dps2: 500.0
    # Retries of idempotent queries (position, velocity, status) after a timeout or drop.
    query_retries: 2
    # Command spellings that differ between firmware versions (defaults shown).
    commands:
      freerun: "FREERUN F{rate:.6f}"
      velocity_query: VFBK

  # IKA hot plate over the NAMUR serial protocol (optional). Any pyserial URL works.
  hotplate:
    url: /dev/ttyUSB0
    # NAMUR default 9600 7E1 (a Linux pseudo-terminal needs 8N1).
    baudrate: 9600
    bytesize: 7
    parity: E
    stopbits: 1
    timeout_s: 1.0
    # Station limit on any setpoint, deg C (the plate's own safety dial also caps it).
    max_temp_c: 120.0
    # Temperature the thermal protocol cools back to before it ends.
    safe_temp_c: 30.0

  # Keysight N9010A EXA signal analyzer over VISA (optional, spectrum procedure).
  spectrum_analyzer:
    resource: "TCPIP0::192.168.1.22::5025::SOCKET"
    timeout_s: 5.0

# Which die is on which HF2 output and input (at least one entry). Two entries may not
# share a drive output or a sense input. If a drive output is listed in
# instruments.tabor.hf2_outputs, the tabor section must be present and valid.
wiring:
  # Catalog device id (lower-case letters, digits and '-'): selects the die's model,
  # pull-in voltage and nominal frequencies from the device catalog.
  - device: cantilever-1
    # HF2 signal output (0 or 1) wired to the drive electrode; here through the Tabor,
    # since 1 is listed in instruments.tabor.hf2_outputs.
    drive_output: 1
    # HF2 signal input (0 or 1) of the sense electrode, through the HF2TA channel of the
    # same index when there is an HF2TA.
    sense_input: 0

# Safety limits that protect the dies (optional section; defaults shown).
limits:
  # Fraction of the device's pull-in voltage allowed at the die, 0 < m <= 1. Default 0.8.
  die_voltage_margin: 0.8
  # Absolute cap on the die voltage, volts (> 0), applied on top of the margin;
  # null for none. Default null.
  max_die_voltage_v: null
