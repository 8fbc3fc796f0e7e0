# Used only with `snakemake --use-conda`; the default runs use the project's .venv.
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - -e ../..[cpu]
