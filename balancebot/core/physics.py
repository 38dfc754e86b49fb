"""Physical constants shared by the controller, the simulation and the analysis."""

GRAVITY_M_S2 = 9.81  # m/s², the value the balance models and the body-weight indices use
