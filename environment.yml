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
  - numpy>=1.23.5
  - scipy>=1.9.2
  - matplotlib>=3.7
  - pytorch-cpu==2.13.0
  - nbformat>=5.7
  - nbclient>=0.7
  - ipykernel>=6.25
  - gymnasium>=1.2
  - tqdm>=4.40
  - scikit-learn>=1.1.3
  # coursekit[cluster] (measured: tests/test_cluster.py passes with 2024.1.0, see pyproject.toml)
  - distributed>=2024.1.0
  # coursekit[fast] (measured with numba 0.68.1, see pyproject.toml)
  - numba>=0.68
  # coursekit[course]
  - jupyterlab>=4.0
  - ipywidgets>=8.0
  - nbval>=0.11
  # coursekit[sb3]
  - stable-baselines3>=2.7
  # coursekit[dev]
  - pytest>=8.0
  - pytest-xdist>=3.5
  - ruff>=0.4
  - pip
  - pip:
      - -e .
