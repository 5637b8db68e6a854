"""Synthetic recordings: the virtual rig (every dataset it writes is labelled synthetic)."""
