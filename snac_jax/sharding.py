"""The run axis over devices: each device trains a block of seeds of every agent config.

Every array of a program's state has a leading run axis, ordered seed by seed
(`trainer.Layout`), so a block of seeds is a contiguous slice of every array. A
`jax.sharding.Mesh` with one axis, "runs", splits that axis over the devices, and
`jax.shard_map` runs the one-device program of `trainer.make_train` (for
`seeds / devices` seeds) on each block: nothing crosses devices inside the compiled loop.
The global arrays do not depend on the device count, so a checkpoint written on N
devices restores onto any count that divides the seeds.
"""

import dataclasses
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from snac_jax.config import AgentConfig, TrainConfig, as_configs, padded_fields
from snac_jax.trainer import Train, device_count, layout, make_train, multi_host_message

AXIS = "runs"
__all__ = [
  "AXIS",
  "device_count",
  "initialize",
  "make_mesh",
  "make_sharded_train",
  "run_sharding",
  "sharded",
]


def initialize(
  coordinator: str | None = None, num_processes: int | None = None, process_id: int | None = None
) -> None:
  """Joins this process to a multi-host program (`jax.distributed.initialize`; arguments
  left None are JAX's to find, e.g. under SLURM). Call it before anything uses JAX."""
  # Collectives between CPU processes (it changes nothing for GPUs, which use NCCL).
  jax.config.update("jax_cpu_collectives_implementation", "gloo")
  jax.distributed.initialize(coordinator, num_processes, process_id)


def make_mesh(devices: int) -> Mesh:
  """A one-axis mesh over the first `devices` devices (of every process)."""
  return Mesh(np.asarray(jax.devices()[:devices]), (AXIS,))


def run_sharding(mesh: Mesh) -> NamedSharding:
  """The leading (run) axis split over `mesh`."""
  return NamedSharding(mesh, PartitionSpec(AXIS))


def sharded(tree, mesh: Mesh):
  """`tree`'s arrays (or shapes) with their leading axis split over `mesh`."""
  sharding = run_sharding(mesh)
  if all(isinstance(x, jax.ShapeDtypeStruct) for x in jax.tree.leaves(tree)):
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sharding), tree)
  return jax.device_put(tree, sharding)


def make_sharded_train(
  agent_config: AgentConfig | Sequence[AgentConfig], config: TrainConfig, mesh: Mesh
) -> Train:
  """`trainer.make_train`'s functions over every run, each device running the program of
  its block of seeds; the layout is that of all runs. Validates as `make_train` does, and
  checks the replay memory per device."""
  configs = as_configs(agent_config)
  devices = mesh.devices.size
  if jax.process_count() > 1 and devices != jax.device_count():
    raise ValueError(multi_host_message(jax.device_count()))
  if config.seeds % devices:
    raise ValueError(f"{config.seeds} seeds do not divide over {devices} devices")
  local = make_train(configs, dataclasses.replace(config, seeds=config.seeds // devices, devices=1))
  runs, same = PartitionSpec(AXIS), PartitionSpec()
  # check_vma=False: MJX's solver has branches whose outputs JAX's per-device type check
  # cannot match up; every array is per device here, nothing is reduced over devices.
  over = lambda f, in_specs, out_specs: jax.shard_map(
    f, mesh=mesh, in_specs=in_specs, out_specs=out_specs, check_vma=False
  )
  out = {"learned": same, "return_sum": runs, "count": runs, "finite": runs}
  return Train(
    init=over(local.init, runs, runs),
    chunk=over(local.chunk, (runs, runs, same, same), (runs, runs, out)),
    evaluate=over(local.evaluate, (runs, same), runs),
    metrics_like=lambda: jax.tree.map(
      lambda x: jnp.concatenate([x] * devices), local.metrics_like()
    ),
    layout=layout(configs, config.seeds, padded_fields(config)),
  )
