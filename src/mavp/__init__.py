"""mavp: Map-Aware Visuomotor Policies for mobile manipulation."""

__version__ = "0.1.0"
