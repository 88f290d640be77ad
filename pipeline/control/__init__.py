"""Closed-loop AO: DM registration, controllers, the integrator loop (pure numerics)."""
