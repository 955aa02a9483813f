"""flybench: the closed-loop benchmark (perception -> policy -> MAVLink -> simulated vehicle -> render).

A consumer of WorldGen (scene generation, the exact ray-cast renderer, the collision query and the
shard writer) and of mavdeploy (link, Pilot, simulated ArduCopter, policies); WorldGen's core
imports nothing of it.

- ``TaskWorld`` (world.py): a forest or dodge scene seen from the vehicle's pose, its exact clearance;
- ``fly`` (episode.py): one lock-stepped episode over real MAVLink on 127.0.0.1;
- ``run_benchmark`` (runner.py): every episode of a spec, written as shards (store.py), resumed,
  summarised with a top-down PNG of the paths (plot.py); ``flybench`` (cli.py) on the command line.
"""

from .episode import Episode, fly
from .runner import fly_episode, run_benchmark, summarise
from .world import TaskWorld

__all__ = ["Episode", "TaskWorld", "fly", "fly_episode", "run_benchmark", "summarise"]
