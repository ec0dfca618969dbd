"""metacomp-lite: a reproduction of MetaComp (learning to adapt for online depth completion).

Modules (see docs/architecture.md): geometry, losses, metrics, nets, model, data, sparsify,
meta, train, online, specs, scheduler, store, experiments, table, tables, paper_claims, report, figures,
schematics, profiles, defaults, cli.
"""

__version__ = "0.1.0"
