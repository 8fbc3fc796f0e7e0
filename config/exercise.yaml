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

meshes:
  # The exercise's meshes with their own NOFF normals (bunny: not unit length, renormalised;
  # cat: unit, with a boundary). A given sigma means the file's normals define f, as in
  # the exercise. The smoothed meshes are written as .off.
  datasets:
    ex_bunny: {source: "{shared_data}/meshes/exercise/bunny.off"}
    ex_cat:   {source: "{shared_data}/meshes/exercise/cat.off"}
    # exercise 1.5: the noisy fandisk against its clean version (same vertex order);
    # the IMLS sweep rounds its edges, the RIMLS stage below keeps them
    fandisk:  {source: "{shared_data}/meshes/sharp/fandisk_noisy0.1.off",
               clean: "{shared_data}/meshes/sharp/fandisk.off", view: [1.0, 0.8, 1.6]}
  sigmas: [1.0, 2.0]      # in mean edge lengths
  iterations: [3]
  auto: false
  method: imls
  cutoff: 3.0
  format: "off"   # quoted: a bare off is YAML for false
  render: {enabled: true, size: 480, view: [0.0, 0.0, 1.0]}
  compare: {enabled: true, filters: [rimls, apss, taubin, laplacian, two_step], filter_scale: 4.0}
warps:
  # The exercise's gingerbread man (348 x 404, RGB on white). Handle sets in the spirit of
  # the paper's Fig. 1, at the figure's joints in pixel coordinates (x right, y down):
  # head (165, 55), neck (165, 118), shoulders (112, 160) and (222, 160), hands (22, 160)
  # and (322, 160), crotch (165, 285), knees (128, 335) and (212, 335), feet (112, 385)
  # and (250, 385) -- read off the image and checked against meshes/2d/woody.obj (same frame).
  images:
    ginger:
      path: "{shared_data}/images/ginger.png"
      handles:
        raise-arm: data/handles/ginger-raise-arm.json
        bend-leg: data/handles/ginger-bend-leg.json
        skeleton: data/handles/ginger-skeleton.json
  methods: [affine, similarity, rigid]
  alpha: 1.0
  grid: 1
  inverse: exact
  interpolation: linear
  border: constant
  fill: white

rimls:
  # Exercise 1.5: feature-preserving smoothing of the noisy fandisk with the library's
  # data-scaled defaults (sigma = 2 mean spacings, sigma_n 0.4, sigma_r 0.5, normal pre-filter)
  meshes:
    datasets: [fandisk]
