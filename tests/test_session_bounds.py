"""A long session keeps a bounded number of models (each holds its own frame and prediction
caches): trying seed after seed must not keep every seed's model alive."""

from __future__ import annotations

from ffinit_core.session import MAX_MODELS, InitializerSession


def test_models_are_kept_for_the_most_recent_seeds_only(sim_seq):
    built: list[int] = []

    def make_model(name, sequence, seed, cache_dir):
        built.append(seed)
        return object()

    session = InitializerSession(sim_seq(duration_s=3.0), make_model=make_model)
    for seed in range(8):
        session.model(session.config({"seed": seed}))
    assert built == list(range(8))  # one model per seed, built once each
    assert len(session._models) == MAX_MODELS
    session.model(session.config({"seed": 7}))  # recent: reused
    assert built == list(range(8))
    session.model(session.config({"seed": 0}))  # dropped long ago: built again
    assert built == [*range(8), 0]
    assert len(session._models) == MAX_MODELS
