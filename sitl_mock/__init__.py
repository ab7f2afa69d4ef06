"""sitl_mock."""
