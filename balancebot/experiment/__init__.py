"""The simulated study: campaigns, fault matrix, sweeps, tuning, executors."""
