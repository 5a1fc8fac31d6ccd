"""Physical model of the floating-gate synaptic transistor array and its calibration."""
