# mlspipe default experiment: runs without ../shared, on data generated in code.
# Every key is documented (with its default) in workflow/schemas/config.schema.yaml.
# Other experiments: config/*.yaml, run with `snakemake --cores 2 --configfile config/NAME.yaml`.

curves:
  # Generated curves lie within about [-1, 1]^2, so one sigma list suits them all.
  datasets:
    ellipse: {generate: {shape: ellipse, n: 120, noise: 0.01, seed: 1}}
    sine:    {generate: {shape: sine, n: 101, noise: 0.01, seed: 2}}
    square:  {generate: {shape: square, n: 160, noise: 0.005, seed: 3}}
    # noise and 5% outliers, for the RIMLS stage below
    square_outliers: {generate: {shape: square, n: 160, noise: 0.005, outliers: 0.05, seed: 3}}
    star_outliers:   {generate: {shape: star, n: 200, noise: 0.005, outliers: 0.05, seed: 4}}
  sigmas: [0.04, 0.08, 0.16]
  resolution: 256
  margin: 0.15
  cutoff: 3.0

meshes:
  # The bunny shipped in the pymeshlab wheel (28k vertices) with seeded Gaussian noise of
  # 0.5% of its bbox diagonal per axis (the quality case of docs/meshes.md), and a
  # generated noisy sphere. The clean meshes are the ground truth of the comparison.
  datasets:
    bunny:  {source: "pymeshlab:bunny.obj", noise: 0.005, seed: 1}
    sphere: {source: "primitive:sphere", resolution: 40, noise: 0.005, seed: 2}
    # sharp edges for the RIMLS stage: 16 x 16 squares per face, noise 0.1 edge lengths
    box:    {source: "primitive:box", resolution: 32, noise: 0.0036, seed: 3, view: [1.0, 0.7, 1.3]}
  sigmas: [1.5, 2.5]      # in mean edge lengths
  iterations: [5]
  auto: true              # plus the fully automatic `mlspipe smooth MESH -o OUT`
  method: auto            # imls for the sigma sweeps, apss for the automatic run
  cutoff: 3.0
  format: ply
  render: {enabled: true, size: 480, view: [0.0, 0.0, 1.0]}
  compare: {enabled: true, filters: [rimls, apss, taubin, laplacian, two_step], filter_scale: 4.0}
warps:
  # Both images are drawn in code (results/warps/images/). The gingerbread man is drawn in
  # the 348 x 404 frame of the exercise's ginger.png, so the same handle files fit both.
  images:
    gingerbread:
      generate: {kind: gingerbread}
      handles:
        raise-arm: data/handles/ginger-raise-arm.json
        bend-leg: data/handles/ginger-bend-leg.json
        skeleton: data/handles/ginger-skeleton.json
    checker:
      generate: {kind: checker, width: 400, height: 400}
      handles:
        twist: data/handles/checker-twist.json
  methods: [affine, similarity, rigid]
  alpha: 1.0
  grid: 1
  inverse: exact
  interpolation: linear
  border: constant
  fill: auto

rimls:
  # Robust implicit MLS (issue 4): IMLS | RIMLS figures of these curves at the same sigma,
  # and feature-preserving smoothing of these meshes (a row in their comparison tables).
  meshes:
    datasets: [box]
    kernel: gaussian
    sigma_n: 0.4
    sigma_r: 0.5
    max_refit: 3
    max_iters: 15
    passes: 1
    normal_filter: true
  curves:
    datasets: [square_outliers, star_outliers]
    sigma: 0.06
    kernel: gaussian
    sigma_n: 0.4
    sigma_r: 0.5
    max_refit: 3
