# The book's table of contents: the chapters (numbered), then the reference pages.
format: jb-book
root: index
parts:
  - caption: Chapters
    numbered: 1
    chapters:
      - file: chapters/01_bicycle_model
      - file: chapters/02_lpv_embedding
      - file: chapters/03_references_constraints
      - file: chapters/04_nmpc
      - file: chapters/05_lpvmpc
      - file: chapters/06_reproducing_the_paper
      - file: chapters/07_stability
      - file: chapters/08_beyond_the_paper
      - file: chapters/09_moving_obstacles
  - caption: Reference
    chapters:
      - file: paper-notes
      - file: cli
      - file: file-formats
      - file: api
      - file: campaigns
      - file: instructors
      - file: design
      - file: mutation
      - file: changes
