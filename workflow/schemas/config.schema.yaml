$schema: "https://json-schema.org/draft/2020-12/schema"
title: mlspipe workflow configuration
description: >
  Science parameters and sweep lists of the mlspipe workflow. Every key has a
  default; unknown keys are errors (additionalProperties is false everywhere).
type: object
additionalProperties: false
default: {}
properties:
  shared_data:
    type: string
    default: ../shared/data
    description: >
      Folder of the shared real data (exercise curves, meshes, images). Dataset
      paths may use the placeholder {shared_data}. Relative paths in the config are
      looked up in the working directory, then in the project directory.
  curves:
    type: object
    default: {}
    additionalProperties: false
    description: "The curves stage (exercise 1.1 and 1.2), implicit MLS fields of 2D oriented point sets."
    properties:
      datasets:
        type: object
        description: >
          Named 2D point sets with normals. Each gives either a file ('path': .csv,
          .mat, .xyzn, .ply) or a generator ('generate'); it may override 'sigmas'.
        default:
          ellipse: {generate: {shape: ellipse, n: 120, noise: 0.01, seed: 1}}
        additionalProperties: {$ref: "#/$defs/curve_dataset"}
        propertyNames: {pattern: "^[A-Za-z0-9_.-]+$", description: "Names become file names (letters, digits, _ . -)."}
        minProperties: 1
      sigmas:
        type: array
        description: Gaussian widths σ of the sweep, in the data's units.
        items: {type: number, exclusiveMinimum: 0}
        minItems: 1
        uniqueItems: true
        default: [0.05, 0.1, 0.2]
      resolution:
        type: integer
        minimum: 8
        default: 256
        description: Grid nodes along the longer side of the bounding box.
      margin:
        type: number
        minimum: 0
        default: 0.1
        description: Margin around the bounding box, as a fraction of its longer side.
      cutoff:
        type: number
        exclusiveMinimum: 0
        default: 3.0
        description: Support of the truncated Gaussian, in units of σ.
  meshes:
    type: object
    default: {}
    additionalProperties: false
    description: "The meshes stage (exercise 1.3 and 1.4): smoothing by IMLS projection, renders, checks against PyMeshLab."
    properties:
      datasets:
        type: object
        description: >
          Named meshes. 'source' is 'pymeshlab:NAME' (a mesh shipped in the pymeshlab
          wheel), 'primitive:NAME' (generated: sphere, torus, box) or a file path
          (.off, .ply, .obj; '{shared_data}' expands). Optional seeded Gaussian noise
          makes the source the clean ground truth; each dataset may override the
          sweep lists.
          Empty (the default) skips the stage; config.yaml names the pymeshlab
          bunny with noise and a noisy sphere.
        default: {}
        additionalProperties: {$ref: "#/$defs/mesh_dataset"}
        propertyNames: {pattern: "^[A-Za-z0-9_.-]+$", description: "Names become file names (letters, digits, _ . -)."}
      sigmas:
        type: array
        description: Gaussian widths σ of the sweep, in mean edge lengths of the input mesh.
        items: {type: number, exclusiveMinimum: 0}
        uniqueItems: true
        default: [1.5, 2.5]
      iterations:
        type: array
        description: Projection iterations of the sweep (each combined with every σ).
        items: {type: integer, minimum: 0}
        uniqueItems: true
        default: [5]
      auto:
        type: boolean
        default: true
        description: Also run `mlspipe smooth` with automatic σ, iterations and normals (files sigma~auto_iters~auto).
      method:
        type: string
        enum: [auto, imls, apss]
        default: auto
        description: >-
          MLS definition used by `mlspipe smooth --method`: auto = the constant fit (imls)
          for the sigma sweeps and the sphere fit (apss) for the automatic run.
      cutoff:
        type: number
        exclusiveMinimum: 0
        maximum: 6
        default: 3.0
        description: Support of the truncated Gaussian, in units of σ (at most 6, the range of the projection's exp).
      format:
        type: string
        enum: [ply, "off", obj]
        default: ply
        description: File format of the meshes written by the stage.
      render:
        type: object
        default: {}
        additionalProperties: false
        description: Open3D offscreen renders (input, result and error map, one camera).
        properties:
          enabled: {type: boolean, default: true, description: Render every sweep point.}
          size: {type: integer, minimum: 64, default: 480, description: Pixels per panel side.}
          view:
            type: array
            items: {type: number}
            minItems: 3
            maxItems: 3
            default: [0.0, 0.0, 1.0]
            description: Direction from the mesh's centre to the camera.
      compare:
        type: object
        default: {}
        additionalProperties: false
        description: Reference checks (`mlspipe compare`) with a CSV/JSON table and a bar chart per mesh.
        properties:
          enabled: {type: boolean, default: true, description: Run the comparison for every mesh.}
          filters:
            type: array
            items: {type: string, enum: [rimls, apss, taubin, laplacian, two_step]}
            default: [rimls, apss, taubin, laplacian, two_step]
            description: PyMeshLab filters to run beside ours.
          filter_scale:
            type: number
            exclusiveMinimum: 0
            default: 4.0
            description: FilterScale of PyMeshLab's RIMLS and APSS.
  warps:
    type: object
    default: {}
    additionalProperties: false
    description: >
      The warps stage (exercise part 2): moving-least-squares image deformation
      (Schaefer, McPhail, Warren 2006) over images x handle sets x methods.
    properties:
      images:
        type: object
        description: >
          Named images. Each gives either a file ('path') or an image drawn in code
          ('generate'), and its handle sets: name -> JSON handle file.
        default:
          gingerbread:
            generate: {kind: gingerbread}
            handles: {raise-arm: data/handles/ginger-raise-arm.json}
        additionalProperties: {$ref: "#/$defs/warp_image"}
        propertyNames: {pattern: "^[A-Za-z0-9_.-]+$", description: "Names become file names (letters, digits, _ . -)."}
        minProperties: 1
      methods:
        type: array
        description: MLS deformations of the sweep.
        items: {type: string, enum: [affine, similarity, rigid]}
        minItems: 1
        uniqueItems: true
        default: [affine, similarity, rigid]
      alpha:
        type: number
        exclusiveMinimum: 0
        maximum: 5
        default: 1.0
        description: Weight exponent of point handles, w = 1/|p - v|^(2 alpha) (segments use 2); at most 5.
      grid:
        type: integer
        minimum: 1
        default: 1
        description: Grid step in pixels where the MLS map is evaluated (1 = every pixel).
      inverse:
        type: string
        enum: [exact, swap]
        default: exact
        description: >
          Backward map for cv2.remap: 'exact' inverts the paper's forward map by
          rasterising the deformed grid; 'swap' solves MLS from the targets to the sources.
      interpolation:
        type: string
        enum: [nearest, linear, cubic, lanczos]
        default: linear
        description: cv2.remap interpolation.
      border:
        type: string
        enum: [constant, replicate, reflect, reflect101, wrap]
        default: constant
        description: How source positions outside the image are read ('constant' uses the fill colour).
      fill:
        type: string
        default: auto
        description: >
          Colour outside the deformed image: 'auto' (transparent for images with alpha,
          white otherwise), 'transparent', 'white', 'black', '#rrggbb[aa]' or 'r,g,b[,a]'.
  rimls:
    type: object
    default: {}
    additionalProperties: false
    description: "The RIMLS stage (exercise 1.5, issue 4): robust, feature-preserving implicit MLS."
    properties:
      curves:
        type: object
        default: {}
        additionalProperties: false
        description: >
          RIMLS fields of 2D curves from curves.datasets, each shown beside the IMLS
          field at the same sigma (mlspipe field --method rimls, mlspipe plot-fields).
        properties:
          datasets:
            type: array
            items: {type: string}
            uniqueItems: true
            default: []
            description: Names from curves.datasets to run RIMLS on (none by default).
          sigma:
            type: number
            exclusiveMinimum: 0
            default: 0.06
            description: >
              Gaussian width σ of both panels, in the data's units (the library's own
              default, 2 mean sample spacings, is 0.077 on the 160-sample square and 0.057 on
              the 200-sample star).
          kernel:
            type: string
            enum: [gaussian, meshlab]
            default: gaussian
            description: "Spatial weight: Gaussian with global σ, or MeshLab's compact kernel with a radius per sample."
          filter_scale:
            type: number
            exclusiveMinimum: 0
            default: 2.0
            description: MeshLab kernel support in units of the per-sample radius d16/2 (kernel meshlab only).
          sigma_n:
            type: number
            exclusiveMinimum: 0
            default: 0.4
            description: Width of the normal weight (0.5 sharp .. 2 smooth).
          sigma_r:
            type: number
            minimum: 0
            default: 0.5
            description: Width of the residual weight relative to σ; 0 disables it (as MeshLab).
          max_refit:
            type: integer
            minimum: 1
            default: 3
            description: Robust fits per evaluation at most, the first plain fit included.
          max_iters:
            type: integer
            minimum: 1
            default: 15
            description: Projection steps per point at most (used for the log's sample-projection diagnostic).
      meshes:
        type: object
        default: {}
        additionalProperties: false
        description: >
          Feature-preserving smoothing of meshes from meshes.datasets (mlspipe smooth --method
          rimls), rendered and added as a row of their comparison tables.
        properties:
          datasets:
            type: array
            items: {type: string}
            uniqueItems: true
            default: []
            description: Names from meshes.datasets to smooth with RIMLS (none by default).
          kernel:
            type: string
            enum: [gaussian, meshlab]
            default: gaussian
            description: "Spatial weight: Gaussian with a global σ (2 mean sample spacings), or MeshLab's compact kernel with a radius per sample."
          filter_scale:
            type: number
            exclusiveMinimum: 0
            default: 2.0
            description: MeshLab kernel support in units of the per-sample radius d16/2 (kernel meshlab only).
          sigma_n:
            type: number
            exclusiveMinimum: 0
            default: 0.4
            description: Width of the normal weight (0.5 sharp .. 2 smooth).
          sigma_r:
            type: number
            minimum: 0
            default: 0.5
            description: Width of the residual weight relative to σ; 0 disables it (as MeshLab).
          max_refit:
            type: integer
            minimum: 1
            default: 3
            description: Robust fits per evaluation at most, the first plain fit included.
          max_iters:
            type: integer
            minimum: 1
            default: 15
            description: Projection steps per vertex within one pass (MeshLab's MaxProjectionIters).
          passes:
            type: integer
            minimum: 1
            default: 1
            description: Passes over the mesh (mlspipe smooth --iterations with --method rimls).
          normal_filter:
            type: boolean
            default: true
            description: Bilateral pre-filter of the mesh's own normals (false = MeshLab's filter).
$defs:
  curve_dataset:
    type: object
    additionalProperties: false
    properties:
      path:
        type: string
        description: Point-set file; '{shared_data}' expands to the shared_data key.
      generate:
        type: object
        additionalProperties: false
        required: [shape]
        description: A curve generated in code (mlspipe generate-curve), seeded.
        properties:
          shape: {type: string, enum: [ellipse, sine, square, star], description: Curve to sample.}
          n: {type: integer, minimum: 3, description: Number of samples.}
          noise: {type: number, minimum: 0, default: 0.0, description: Std of Gaussian position noise.}
          normal_noise: {type: number, minimum: 0, default: 0.0, description: Std of normal rotation (radians).}
          outliers: {type: number, minimum: 0, exclusiveMaximum: 1, default: 0.0, description: Fraction of outliers.}
          seed: {type: integer, minimum: 0, default: 0, description: Random seed.}
      sigmas:
        type: array
        items: {type: number, exclusiveMinimum: 0}
        minItems: 1
        uniqueItems: true
        description: σ values for this dataset (default curves.sigmas).
  mesh_dataset:
    type: object
    additionalProperties: false
    required: [source]
    properties:
      source:
        type: string
        # a primitive must be one mlspipe draws; anything else is a pymeshlab name or a path
        pattern: "^(?!primitive:)|^primitive:(sphere|torus|box)$"
        description: "pymeshlab:NAME, primitive:NAME (sphere, torus, box) or a mesh file ('{shared_data}' expands)."
      clean:
        type: string
        description: >
          A clean mesh file with the same vertex order, the ground truth of the
          comparison when the source is itself noisy (fandisk_noisy0.1.off beside
          fandisk.off); '{shared_data}' expands. Without it the clean mesh is the source.
      resolution: {type: integer, minimum: 4, default: 40, description: Resolution of a generated primitive.}
      noise:
        type: number
        minimum: 0
        default: 0.0
        description: Std of the Gaussian vertex noise per axis, as a fraction of the bbox diagonal (0 = none; the file's normals are then kept).
      seed: {type: integer, minimum: 0, default: 0, description: Seed of the noise.}
      sigmas:
        type: array
        items: {type: number, exclusiveMinimum: 0}
        uniqueItems: true
        description: σ values in mean edge lengths for this mesh (default meshes.sigmas).
      iterations:
        type: array
        items: {type: integer, minimum: 0}
        uniqueItems: true
        description: Iteration counts for this mesh (default meshes.iterations).
      auto: {type: boolean, description: Also run the automatic choice (default meshes.auto).}
      view:
        type: array
        items: {type: number}
        minItems: 3
        maxItems: 3
        description: Camera direction of this mesh's renders (default meshes.render.view).
  warp_image:
    type: object
    additionalProperties: false
    required: [handles]
    properties:
      path:
        type: string
        description: Image file; '{shared_data}' expands to the shared_data key.
      generate:
        type: object
        additionalProperties: false
        required: [kind]
        description: An image drawn in code (mlspipe make-image).
        properties:
          kind: {type: string, enum: [gingerbread, checker], description: Image to draw.}
          width: {type: integer, minimum: 16, description: Width in pixels (default 348 gingerbread, 400 checker).}
          height: {type: integer, minimum: 16, description: Height in pixels (default 404 gingerbread, 400 checker).}
          seed: {type: integer, minimum: 0, default: 0, description: Seed of the texture.}
      handles:
        type: object
        minProperties: 1
        description: Handle sets, name -> JSON file (see mlspipe warp --help); '{shared_data}' expands.
        propertyNames: {pattern: "^[A-Za-z0-9_.-]+$"}
        additionalProperties: {type: string}
