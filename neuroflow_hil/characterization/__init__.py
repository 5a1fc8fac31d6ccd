"""Bench characterisation: the Fig. 2 measurement sequences, run store, plots and fitting."""
