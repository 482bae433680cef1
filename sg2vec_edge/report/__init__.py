"""Reports built from profile files."""
