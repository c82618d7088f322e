"""Cao, Bui, Takács & Orosz, *Autonomous Unicycle: Modeling, Dynamics, and Control* (placeholder)."""
