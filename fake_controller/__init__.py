"""fake_controller package."""
