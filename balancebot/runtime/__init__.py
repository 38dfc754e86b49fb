"""The loop, its roles, the session and its run log, real-time hygiene."""
