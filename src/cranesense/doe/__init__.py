"""Designs of experiments over the crane's input space, and the safe operating envelope."""
