"""kvp_client package."""
