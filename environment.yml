# conda route:  conda env create -f environment.yml && conda activate coursekit
# conda-forge only: its pytorch-cpu build is the same torch as the pip pin (torch==2.13.0, CPU);
# the old `pytorch` channel stopped at 2.5 and clashes with conda-forge's MKL.
# Keep the package list and the lower bounds in step with pyproject.toml
# (tests/test_packaging.py checks it).
name: coursekit
channels:
  - conda-forge
  - nodefaults
dependencies:
  - python>=3.10
  - numpy>=1.26.4
  - scipy
  - matplotlib
  - pytorch-cpu==2.13.0
  - nbformat
  - nbclient
  - ipykernel
  - gymnasium>=1.2
  - tqdm
  - scikit-learn
  # coursekit[cluster]
  - distributed
  # coursekit[course]
  - jupyterlab
  - ipywidgets
  - nbval
  # coursekit[sb3]
  - stable-baselines3
  # coursekit[dev]
  - pytest
  - pytest-xdist
  - ruff
  - pip
  - pip:
      - -e .
