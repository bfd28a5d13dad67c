"""dexforge stages."""
