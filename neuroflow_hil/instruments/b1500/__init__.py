"""Keysight B1500A parameter analyzer.

`commands` builds FLEX command strings, `data` parses (and writes) the ASCII data formats,
`limits` holds the modules' ranges, `driver` is the pyvisa controller, `simulator` and
`server` are the simulated instrument on TCP, `sim.yaml` the pyvisa-sim grammar file.
"""
