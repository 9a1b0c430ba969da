"""pamtune: design, simulate, sense and tune systems driven by pneumatic artificial muscles."""
from __future__ import annotations

__version__ = "0.1.0"
