"""deploy part of dogzilla-gait."""

from __future__ import annotations
