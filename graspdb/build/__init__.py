"""The offline builder: what to build and skip (buildplan), one part's rows and keys (partrows), a
pair's inputs (pairside), where its parts come from (partsource), what tasks and pairs files ask
for (taskbuild, sequence_build, catalogue), where items are computed (fanout: serial or Dask),
writing them as they arrive (buildrun), the report (buildreport) and the entry points (builder).

Modules:

- ``builder``: The offline builder's entry points: what to build, computed and written a
  transaction each.
- ``buildplan``: Planning a build: which parts and pairs to compute, which to skip, how to
  commit them.
- ``buildreport``: What a build did: one report per part and per pair, and the summary of a
  whole build.
- ``buildrun``: Running a build plan: submit every item, write each commit group as its results
  arrive.
- ``catalogue``: Pairs files (``graspdb build --pairs FILE.toml``): a catalogue of parts and
  pairs.
- ``fanout``: Where a build's items are computed: in this process, or on a Dask cluster.
- ``localpool``: A build's items on forked processes of this machine: the local default
  executor.
- ``pairside``: What a pair's build needs of each of its parts, from fresh rows or from the
  store.
- ``partsource``: Where a build's parts come from: mesh files or the store, and the one check
  that two different meshes are never stored as one part.
- ``partrows``: One part's rows: what ``graspdb build`` stores for a part, and the keys it is
  known by.
- ``sequence_build``: What a ``graspdb-task/2`` task needs: its parts and its disassembly graph.
- ``taskbuild``: What tasks ask the builder for: their parts, their pairs, and checks of their
  poses.
"""
