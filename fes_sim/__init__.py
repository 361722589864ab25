"""Tools around the graph: process management (``processes``), launch, benchmarks."""
