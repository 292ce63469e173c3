"""Work built on the model: calibration (`calibrate`), batch sweeps (`sweep`), CPU cores
and Dask workers (`runtime`), and the reports (`reports`) and figures (`plots`) of it all."""
