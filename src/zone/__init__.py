"""zone: teacher-student curriculum generation with the ZONE techniques (REJECT, GRAD)."""

__version__ = "0.1.0"
