"""flightstack package."""
