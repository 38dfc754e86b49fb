"""Control stages: wrench processing, strategies (reference generator), admittance, whole body."""
