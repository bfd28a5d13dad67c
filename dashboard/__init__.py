"""dexforge dashboard."""
