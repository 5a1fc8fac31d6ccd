"""Bench instruments: controllers over VISA and simulated twins served on local TCP sockets."""
