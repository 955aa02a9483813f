"""WorldGen: declarative TOML scene specs -> sharded datasets with exact ground truth.

Public entry points: :func:`worldgen.spec.load_spec`, :func:`worldgen.jobs.render_dataset`,
and the loader in :mod:`worldgen.data`. The shard format is documented in docs/FORMAT.md.
"""

__version__ = "0.1.0"
