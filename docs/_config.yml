# Jupyter Book 1.x (Sphinx) configuration of the mpcbook book; `make book` builds it (docs/design.md, "The book").
title: "mpcbook: NMPC and LPVMPC for obstacle avoidance"
author: the mpcbook authors
copyright: "2026"
only_build_toc_files: true
exclude_patterns: [_build, "**.ipynb_checkpoints", _ext]

execute:
  # The chapters are executed once by mpcbook.book (the tests or `make book`); the book only renders them.
  execute_notebooks: "off"

parse:
  myst_enable_extensions: [colon_fence, dollarmath, amsmath, deflist]
  myst_dmath_double_inline: true
  myst_heading_anchors: 3

html:
  use_repository_button: false
  use_issues_button: false
  use_edit_page_button: false
  use_multitoc_numbering: true
  home_page_in_navbar: true
  extra_footer: "Built from the mpcbook repository; the mathematics is typeset by a bundled MathJax, without a network."

launch_buttons:
  notebook_interface: jupyterlab
  binderhub_url: ""
  jupyterhub_url: ""
  thebe: false
  colab_url: ""

repository:
  url: ""

sphinx:
  extra_extensions:
    - sphinx.ext.autodoc
    - sphinx.ext.napoleon
    - sphinx_exercise
    - sphinx-mathjax-offline
  local_extensions:
    mpcbook_offline: _ext
  config:
    # bundled MathJax 3 (sphinx-mathjax-offline copies it into _static/mathjax): no CDN at reading time
    mathjax_path: mathjax/tex-chtml.js
    numfig: true
    math_numfig: true
    math_eqref_format: "({number})"
    napoleon_google_docstring: false
    napoleon_numpy_docstring: true
    napoleon_use_rtype: false
    autodoc_typehints: none
    autodoc_member_order: bysource
    autodoc_default_options:
      members: true
      show-inheritance: false
    add_module_names: false
    html_show_sourcelink: false
    html_theme_options:
      use_download_button: false
      use_fullscreen_button: false
      repository_url: ""
      navigation_with_keys: false
    html_context:
      default_mode: light
