"""The checks of each lab: a module per lab (``lab1`` ... ``lab4``).

Students import ``check`` and the lab's helpers from here (``from coursekit.labs.lab1 import
check, follow_policy``). Each module also declares its questions the one way this package
knows: the reference answer is a function decorated with ``@lab.question(...)``, its public
cases a function decorated with ``@qN.public_cases``; hidden cases live in instructor-only
cells of the solution notebook. Reference answers never reach a graded kernel: inside the
grader's sandbox this folder is empty and the kernel imports views of these modules in which
every ``@lab.question`` body only raises (``coursekit.grading.sandbox.lab_views``).
"""
