"""The maze: levels, the student's world, the editor's rules, held-out mazes, solver, pictures."""

from zone.envs.maze.editor import Editor, EditorState
from zone.envs.maze.env import NUM_ACTIONS, Actions, Maze, Observation, State
from zone.envs.maze.level import Level
from zone.envs.maze.prefabs import LevelFamily
from zone.envs.maze.solver import Solution, optimal_return, solve

__all__ = [
    "Actions", "Editor", "EditorState", "Level", "LevelFamily", "Maze", "NUM_ACTIONS",
    "Observation", "Solution", "State", "optimal_return", "solve",
]
