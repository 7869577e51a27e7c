# conda env create -f environment.yml && conda activate minivista
name: minivista
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - -e .[test,notebooks]
