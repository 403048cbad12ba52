"""The output layer: writers that never change a run's state (`writers`: CSV, atomic files,
triggers), VTK series for ParaView (`vtk`) and pictures (`pictures`)."""
