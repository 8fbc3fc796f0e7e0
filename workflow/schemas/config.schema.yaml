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
      paths may use the placeholder {shared_data}. Relative to the working directory.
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
        minProperties: 1
      sigmas:
        type: array
        description: Gaussian widths σ of the sweep, in the data's units.
        items: {type: number, exclusiveMinimum: 0}
        minItems: 1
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
        description: σ values for this dataset (default curves.sigmas).
