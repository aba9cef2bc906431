"""Course tools: the student edition of the chapters and the batch grader.

* :mod:`.assign` writes the student edition (``mpcbook assign --out DIR``): every chapter
  as a notebook without its solution cells and outputs, plus a README for students.
* :mod:`.grade` grades submitted notebooks (``mpcbook grade SUBMISSION... --out DIR``):
  each in its own kernel under a time limit, in parallel, with ``grades.csv``, one
  feedback file per submission and, on request, Gradescope's ``results.json``.
* :mod:`.runner` executes one submission with the grader's own cells appended;
  :mod:`.harness` is what those cells run inside the kernel.
* :mod:`.solutions` loads the instructors' reference solutions from a checkout's
  ``solutions/`` folder (they are not part of the installed package).

``docs/instructors.md`` is the instructors' guide.
"""
