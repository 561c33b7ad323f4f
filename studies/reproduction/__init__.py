"""The reproduction study behind docs/reproduction.md, one module per part of the paper.

``python studies/reproduce_paper.py`` runs every part and writes the document and its figures.
Every number the document shows carries one tag (see :mod:`.common`): reproduced (derived from
Table 1 and compared with the paper), calibrated (a free input chosen to match the paper) or
assumed (an input the paper does not give).
"""
