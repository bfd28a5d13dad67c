"""dexforge artifacts."""
