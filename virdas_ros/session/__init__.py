"""A whole session's graph: composed in one process (``graph.ComposedGraph``, what ``virdas run``
builds) or one process per node (``launch.ProcessGraph``, the fault drills' and benchmarks')."""
