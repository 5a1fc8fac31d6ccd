# pyvisa-sim description of a B1500A with two HRSMUs (gate = slot 1, drain = slot 2): the exact
# FLEX strings the `visa://` backend sends for open, spot read, SMU gate pulse, staircase
# sweep, pause and close. Any other command lands in the error queue and ERRX? reports it,
# so a change of the command grammar fails the tests. Static replies only: the device
# physics lives in the stateful simulator (`neuroflow-hil instrument serve b1500`).
# Modelled on QCoDeS's keysight_b1500 sim file.
spec: "1.1"
devices:
  B1500A:
    eom:
      GPIB INSTR:
        q: "\r\n"
        r: "\r\n"
    error:
      error_queue:
        - q: "ERRX?"
          default: '+0,"No Error."'
          command_error: '+100,"Undefined GPIB command."'
    dialogues:
      - q: "*IDN?"
        r: "Agilent Technologies,B1500A,SIMYAML,A.06.01.2019.0423"
      - q: "UNT? 0"
        r: "B1517A,0;B1517A,0;0,0;0,0;0,0;0,0;0,0;0,0;0,0;0,0"
      - q: "*RST"
      - q: "FMT 21,0"
      - q: "CN 1,2"
      - q: "CL"
      - q: "DZ"
      - q: "DV 1,0,0,0.001"
      - q: "DV 2,0,0,0.001"
      - q: "DV 2,0,1,0.001"
      - q: "TI 2"
        r: "000BI+1.234560E-07"
      # one -10 V, 1 ms gate pulse from the pulsed SMU
      - q: "PT 0,0.001,0"
      - q: "PV 1,0,0,-10,0.001"
      - q: "MM 3,1"
      # a one-point staircase sweep at 2 V with a 1 ms step delay
      - q: "WT 0,0.001,0,0,0"
      - q: "WM 1,2"
      - q: "WV 1,1,0,2,2,1,0.001"
      - q: "MM 2,2"
      - q: "XE"
        r: "000AI+1.000000E-13"
      - q: "PA 1"
resources:
  GPIB0::17::INSTR:
    device: B1500A
