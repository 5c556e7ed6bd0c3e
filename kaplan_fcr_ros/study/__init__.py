"""Studies over many parameter sets: sweeps, sensitivity, pass probability, compare, tune."""
