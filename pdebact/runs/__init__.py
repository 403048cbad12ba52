"""The run layer: the run loop (`runner`), sweeps of many runs (`sweep`), reading run folders
back (`results`), pictures made afresh from them (`render`) and the benchmarks (`bench`)."""
