"""Offline datasets: trajectories stored as npz arrays with JSON metadata."""

from .storage import load_trajectories, save_trajectories

__all__ = ["load_trajectories", "save_trajectories"]
