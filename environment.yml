# conda route:  conda env create -f environment.yml && conda activate coursekit
# Keep the package list in step with pyproject.toml (tests/test_packaging.py checks it).
name: coursekit
channels:
  - pytorch
  - conda-forge
dependencies:
  - python>=3.10
  - numpy
  - scipy
  - matplotlib
  - pytorch::pytorch
  - pytorch::cpuonly
  - jupyterlab
  - ipywidgets
  - nbval
  - nbformat
  - nbclient
  - ipykernel
  - gymnasium
  - tqdm
  - scikit-learn
  - distributed
  - pytest
  - pytest-xdist
  - ruff
  - pip
  - pip:
      - -e .
