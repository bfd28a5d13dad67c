"""A toy experiment whose modules import each other, for the tests of what a cache key hashes.

source.py (imports nothing) -> scale.py (imports middle.py, which imports deep.py) -> total.py;
unrelated.py is imported by no stage. Imports inside the package are relative, so a copy of it
under another name works the same.
"""
