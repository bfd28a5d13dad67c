"""dexforge workflow."""
