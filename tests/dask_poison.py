"""Preloaded into test Dask workers (``dask worker --preload``): building the part named
``poison`` kills the worker process at once, as a crash in a native library would."""

import os
import signal

import graspdb.build.fanout as fanout

# Dask may load a preload twice (it reloads the module): wrap the original only once.
_part_task = getattr(fanout, "_unpoisoned_part_task", fanout.part_task)
fanout._unpoisoned_part_task = _part_task


def part_task(part, *args, **kw):
    if part.name == "poison":
        os.kill(os.getpid(), signal.SIGKILL)
    return _part_task(part, *args, **kw)


# Tasks name the function by module and attribute: the workers resolve it to this one.
fanout.part_task = part_task
