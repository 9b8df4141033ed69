"""Code used only as a reference by the tests (the torch twin of the plant, the external closed loop)."""
