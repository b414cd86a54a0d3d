"""The numerical core's foundations: the array namespace and angle helpers."""
