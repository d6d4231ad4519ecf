site_name: torchrl-lp
site_description: Loop Penalty for success-rate reinforcement learning, on TorchRL
repo_name: torchrl-lp
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            members_order: source
            merge_init_into_class: true
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false

validation:
  nav:
    omitted_files: info   # other pages (docs/runs/) may exist outside the nav
    not_found: warn
  links:
    not_found: warn
    anchors: warn

nav:
  - Home: index.md
  - Concepts: concepts.md
  - The loop mask: loop_mask.md
  - Similarity metrics: similarity.md
  - Losses: losses.md
  - TorchRL trainers: trainers.md
  - Recipes: recipes.md
  - Envs:
      - The slip cliff-walk: envs/cliff.md
      - ViZDoom two routes: envs/doom.md
      - PyBullet grasping: envs/grasp.md
      - FrozenLake: frozenlake.md
  - Results:
      - The study: results.md
      - "The recipe path's checks": results_recipe_path.md
      - Cliff tables per seed: runs/cliff/README.md
      - Cliff variant search: runs/cliff/SEARCH.md
  - Benchmarks: benchmarks.md
  - Mutation testing: mutation.md
  - API reference: api.md
  - Contributing: contributing.md
