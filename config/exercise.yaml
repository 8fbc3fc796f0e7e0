# The exercise's own data (needs ../shared/data; see README, "Exercise data").
#   make exercise
#   .venv/bin/snakemake --cores 2 --configfile config/exercise.yaml
# Another location of the data:  ... --configfile config/exercise.yaml --config shared_data=/path/to/data
shared_data: ../shared/data

curves:
  # x in [-2, 2], y in [-1.5, 2.5]; 101 samples 0.04 apart along x. The .mat normals are
  # not unit length (0.001-0.005): load-points renormalises them.
  datasets:
    curve_data1: {path: "{shared_data}/curves/curve_data1.mat"}
    curve_data2: {path: "{shared_data}/curves/curve_data2.mat"}
    curve_data3: {path: "{shared_data}/curves/curve_data3.mat"}
  sigmas: [0.05, 0.1, 0.2, 0.4]
  resolution: 400
  margin: 0.1
  cutoff: 3.0
