"""The checks of each lab: reference answers and public cases (hidden cases live in solutions/)."""
