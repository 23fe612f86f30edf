"""Physical terms of the SPH model, one module per concern (spec sections 2-5)."""
