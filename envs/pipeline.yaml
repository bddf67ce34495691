# The software every rule runs with, for `snakemake --use-conda` (the same pins as
# pyproject.toml's dependencies; tests/test_declarations.py checks that they agree).
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - numpy==2.4.6
      - opencv-contrib-python-headless==5.1.0.95
      - scikit-image==0.26.0
      - control==0.10.2
      - rerun-sdk==0.41.0
      - pydantic==2.14.4
      - snakemake==9.27.1
      - scipy==1.17.1
      - PyYAML==6.0.4
      - matplotlib==3.11.2
      - Pygments==2.21.0
