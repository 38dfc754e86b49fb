"""Balance state of the person: polygon geometry, feet frame, deadband zone, estimator."""
