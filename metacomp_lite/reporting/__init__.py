"""The report: what the study's result store becomes, beside the paper's numbers.

- tables: :mod:`.table_layout` (the Table object, formats, marks), :mod:`.paper_tables` (Tables I-V, S1, S2)
- claims: :mod:`.statistics` (paired intervals, noise floor, power), :mod:`.paper_claims` (the paper's claims
  decided), :mod:`.rerun_verdicts` (two runs compared verdict by verdict)
- figures: :mod:`.paper_figures` (Figs. 4-6), :mod:`.schematics` (Figs. 1-3), :mod:`.table_figures` (Tables II, III
  and V drawn), :mod:`.depthnet_figures`,
  :mod:`.meta_budget`, :mod:`.notebook_views` (what the notebooks show)
- files: :mod:`.report_writer` (tables, claims, the paper_figures README), :mod:`.notebook_export`,
  :mod:`.paper_numbers` (the paper's tables as data)
"""
