"""Unit tests of dogzilla_gait.policies (a package, so module names cannot clash)."""
