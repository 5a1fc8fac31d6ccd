"""Keysight B2200A/B2201A switch matrix: wiring of an array to the analyzer, the pyvisa
controller and a simulated twin."""
