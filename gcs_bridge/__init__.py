"""gcs_bridge."""
