"""Starting the regrasp graph, its command line, demos and benchmarks."""
