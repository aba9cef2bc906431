"""Reference solutions of the chapters' exercises, one module per chapter (not part of the installed package).

Each exercise's answer ``my_NAME`` of the chapter is the function ``NAME`` of the module
``chNN.py`` (exercise 2.1's ``my_lpv_matrices`` is ``ch02.lpv_matrices``), with the same
arguments. Load a module with :func:`mpcbook.course.solutions.load_solutions`; the tests run
every solution through its check, directly and as a filled-in student notebook graded by
``mpcbook grade``. ``make_check_data.py`` writes the checks' stored values from them.
"""
