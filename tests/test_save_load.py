"""Saving and loading (issue 13, item 1): ``embedding.save(path)`` / ``pikempc.save`` and ``pikempc.load``.

Every embedding kind round-trips bit-identically (predictions, expectations, support, weights,
the symbolic mean, controller steps, further updates); the file is read without pickle; a newer,
corrupted, truncated or foreign file and an unfitted embedding are rejected with clear errors.
Also: everything public pickles (controllers, problems, results, embeddings) with identical behaviour.
"""

from __future__ import annotations

import json
import pickle
import zipfile

import casadi as ca
import numpy as np
import pytest

import pikempc as pk
from pikempc.embedding.persistence import FORMAT_VERSION
from pikempc.models import unicycle as uc

ELL, ELL_U, LAM = 1.0, 10.0, 1e-3


@pytest.fixture(scope="module")
def data():
    return uc.sample_data(70, rng=11, current=-0.5)


def _numeric_prior(X, U):
    """A numpy-callable prior: the unicycle prior's step, evaluated by its DiscreteModel (not storable)."""
    return _PRIOR(X, U)


_PRIOR = uc.prior_model()

#: name -> (KernelEmbedding keyword arguments, prior kind)
KINDS = {
    "exact": (dict(fallback=False), "model"),
    "low_rank": (dict(rank=25, fallback=False), "model"),
    "exact_fallback": (dict(fallback=True), "model"),
    "low_rank_fallback": (dict(rank=25, fallback=True), "model"),
    "paper_form": (dict(form="paper", fallback=True), "model"),
    "function_prior": (dict(), "function"),
    "numeric_prior": (dict(fallback=True), "callable"),
    "data_driven": (dict(), None),
    "standardized_window": (dict(standardize=True, max_samples=60), "model"),
    "loo": (dict(regularization="loo", selection_subsample=40), "model"),
    "low_rank_loo": (dict(regularization="loo", rank=20), "model"),
}


def _function_prior():
    """The unicycle prior as a casadi.Function of (x, u)."""
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    return ca.Function("unicycle_prior", [x, u], [uc.prior_model().symbolic(x, u)], ["x", "u"], ["y"])


def _prior(kind):
    return {"model": uc.prior_model, "function": _function_prior, "callable": lambda: _numeric_prior, None: lambda: None}[kind]()


def _fit(data, name, n=None):
    kwargs, prior = KINDS[name]
    kwargs = dict(kwargs)
    if "regularization" not in kwargs:
        kwargs.update(kernel=pk.GaussianKernel(ELL), input_kernel=pk.GaussianKernel(ELL_U), regularization=LAM)
    n = data.X.shape[0] if n is None else n
    return pk.KernelEmbedding(_prior(prior), **kwargs).fit(data.X[:n], data.U[:n], data.Y[:n])


def _roundtrip(emb, tmp_path, **load_kwargs):
    path = emb.save(tmp_path / "embedding.npz", allow_unstored_prior=emb.prior is not None and KINDS_PRIOR_UNSTORED(emb))
    return pk.load(path, **load_kwargs)


def KINDS_PRIOR_UNSTORED(emb):
    return callable(emb.prior) and not isinstance(emb.prior, (pk.DiscreteModel, ca.Function))


def _queries(data):
    rng = np.random.default_rng(2)
    X = np.vstack([data.X[:6] + 0.02, rng.uniform([-3, -3, -np.pi], [3, 3, np.pi], (6, 3))])  # near and far from the data
    U = np.vstack([data.U[:6], rng.uniform([-1, -10], [1, 10], (6, 2))])
    return X, U


def _cost(Y):
    return np.sum((Y[:, :2] - 0.3) ** 2, axis=1)


def _symbolic_mean(emb, X, U):
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    f = ca.Function("mean", [x, u], [emb.symbolic_mean(x, u)])
    return np.array(f.map(X.shape[0])(X.T, U.T)).T


def _assert_same(a, b, data):
    X, U = _queries(data)
    np.testing.assert_array_equal(b.predict(X, U), a.predict(X, U))
    np.testing.assert_array_equal(b.expectation(_cost, X, U), a.expectation(_cost, X, U))
    np.testing.assert_array_equal(b.support(X, U), a.support(X, U))
    np.testing.assert_array_equal(b.weights(X, U), a.weights(X, U))
    np.testing.assert_array_equal(b.embed(pk.TrackingCost([0, 1]))(X, U, np.array([0.2, -0.1])), a.embed(pk.TrackingCost([0, 1]))(X, U, np.array([0.2, -0.1])))
    if a.has_symbolic_form:
        np.testing.assert_array_equal(_symbolic_mean(b, X, U), _symbolic_mean(a, X, U))
    assert repr(b) == repr(a)
    for name in ("n_samples_", "n_features_", "regularization_", "form_", "fallback_rank_", "data_version_", "n_states_", "n_inputs_", "n_outputs_"):
        assert getattr(b, name) == getattr(a, name), name
    assert type(b.representation_) is type(a.representation_)
    assert getattr(b.representation_, "base", None).__class__ is getattr(a.representation_, "base", None).__class__
    declined = [getattr(getattr(e.representation_, "base", e.representation_), "fallback_declined", False) for e in (a, b)]
    assert declined[0] == declined[1]


def _load_kwargs(emb):
    return {"prior": emb.prior} if KINDS_PRIOR_UNSTORED(emb) else {}


@pytest.mark.parametrize("name", sorted(KINDS))
def test_every_kind_round_trips_bit_identically(data, tmp_path, name):
    emb = _fit(data, name)
    loaded = _roundtrip(emb, tmp_path, **_load_kwargs(emb))
    _assert_same(emb, loaded, data)
    if name in ("loo", "low_rank_loo"):
        _assert_same_record(loaded.selection_, emb.selection_)


def _assert_same_record(a, b):
    """Equal dataclasses (ndarray fields compared as arrays, NaN equal to NaN)."""
    import dataclasses

    assert type(a) is type(b)
    for field in dataclasses.fields(a):
        x, y = getattr(a, field.name), getattr(b, field.name)
        if isinstance(y, dict):
            assert x.keys() == y.keys()
            for k in y:
                np.testing.assert_array_equal(x[k], y[k])
        else:
            np.testing.assert_array_equal(x, y)
            assert type(x) is type(y) or isinstance(y, (float, np.floating)), field.name


@pytest.mark.parametrize("name", ["exact", "low_rank", "exact_fallback", "standardized_window"])
def test_round_trip_after_updates_and_updating_the_loaded_embedding(data, tmp_path, name):
    emb = _fit(data, name, n=40)
    emb.update(data.X[40:50], data.U[40:50], data.Y[40:50])  # the exact factor now lives in its growing buffer
    emb.update(data.X[50:55], data.U[50:55], data.Y[50:55])
    loaded = _roundtrip(emb, tmp_path, **_load_kwargs(emb))
    _assert_same(emb, loaded, data)
    for model in (emb, loaded):
        model.update(data.X[55:70], data.U[55:70], data.Y[55:70])
    _assert_same(emb, loaded, data)
    assert loaded.n_samples_ == emb.n_samples_ and loaded.data_version_ == 3


def test_rank_switch_on_update_after_loading(data, tmp_path):
    emb = pk.KernelEmbedding(uc.prior_model(), kernel=pk.GaussianKernel(ELL), input_kernel=pk.GaussianKernel(ELL_U), rank=30).fit(data.X[:20], data.U[:20], data.Y[:20])
    loaded = _roundtrip(emb, tmp_path)
    for model in (emb, loaded):
        model.update(data.X[20:], data.U[20:], data.Y[20:])  # past the rank: both switch to the low-rank system
    assert "LowRank" in type(getattr(loaded.representation_, "base", loaded.representation_)).__name__
    _assert_same(emb, loaded, data)


@pytest.mark.parametrize("prior", ["model", None])
def test_an_embedding_fitted_on_no_data_round_trips_and_learns(data, tmp_path, prior):
    emb = pk.KernelEmbedding(_prior(prior), kernel=pk.GaussianKernel(ELL), input_kernel=pk.GaussianKernel(ELL_U)).fit(np.zeros((0, 3)), np.zeros((0, 2)), np.zeros((0, 3)))
    loaded = _roundtrip(emb, tmp_path)
    assert loaded.n_features_ == 0
    _assert_same(emb, loaded, data)
    for model in (emb, loaded):
        model.update(data.X[:10], data.U[:10], data.Y[:10])
    _assert_same(emb, loaded, data)


def test_an_autonomous_embedding_round_trips(tmp_path):
    g = np.random.default_rng(0)
    X = g.uniform(-1, 1, (30, 2))
    Y = X @ np.array([[0.9, 0.1], [-0.1, 0.9]]) + 0.01 * g.normal(size=X.shape)
    emb = pk.KernelEmbedding(kernel=pk.GaussianKernel(0.7), regularization=1e-3).fit(X, Y=Y)
    loaded = _roundtrip(emb, tmp_path)
    Xq = g.uniform(-1.5, 1.5, (8, 2))
    np.testing.assert_array_equal(loaded.predict(Xq), emb.predict(Xq))
    np.testing.assert_array_equal(loaded.rollout(Xq[:2], n_steps=4), emb.rollout(Xq[:2], n_steps=4))
    np.testing.assert_array_equal(loaded.support(Xq), emb.support(Xq))


def _stage(x, u, reference):
    return ca.sumsqr(x[:2] - reference) + 1e-3 * ca.sumsqr(u / ca.DM([1.0, 10.0]))


def _inside(Y):
    return np.linalg.norm(Y[:, :2], axis=1) < 0.3


def _same_steps(a, b, states, reference):
    for x in states:
        sa, sb = a.step(x, 0, reference), b.step(x, 0, reference)
        np.testing.assert_array_equal(sb.u, sa.u)
        assert sb.info.status == sa.info.status
        np.testing.assert_array_equal(sb.info.cost, sa.info.cost)


@pytest.mark.parametrize("name", ["exact_fallback", "low_rank"])
def test_a_loaded_embedding_drives_every_controller_like_the_original(data, tmp_path, name):
    emb = _fit(data, name)
    loaded = _roundtrip(emb, tmp_path)
    states = [np.array([-0.6, 0.1, np.pi / 2]), np.array([0.2, -0.3, 0.4])]
    reference = np.array([0.5, 0.0])
    cost = pk.TrackingCost([0, 1])

    def controllers(model):
        asc = pk.ActionSetController(model, actions=uc.action_set((3, 5)), cost=cost, constraints=[pk.chance_constraint(_inside, 0.3)], rng=0)
        cc = pk.ContinuousController(pk.ActionSetController(model, actions=uc.action_set((3, 5)), cost=cost), box=uc.INPUT_BOX)
        mpc = pk.MPCController(pk.MPCProblem(model, horizon=3, stage_cost=_stage, n_reference=2, input_box=uc.INPUT_BOX))
        return asc, cc, mpc

    for a, b in zip(controllers(emb), controllers(loaded)):
        ref = np.tile(reference, (3, 1)) if isinstance(a, pk.MPCController) else reference
        _same_steps(a, b, states, ref)


def test_a_discrete_model_round_trips(tmp_path):
    model = uc.prior_model().with_parameters(w1=0.05)
    path = pk.save(model, tmp_path / "model.npz")
    loaded = pk.load(path)
    assert isinstance(loaded, pk.DiscreteModel)
    assert (loaded.name, loaded.dt, loaded.state_names, loaded.input_names, loaded.parameters) == (
        model.name, model.dt, model.state_names, model.input_names, model.parameters)
    g = np.random.default_rng(1)
    X, U = g.uniform(-1, 1, (9, 3)), g.uniform(-1, 1, (9, 2))
    np.testing.assert_array_equal(loaded(X, U), model(X, U))
    np.testing.assert_array_equal(loaded(X, U, {"w2": 0.3}), model(X, U, {"w2": 0.3}))
    # as a prior it gives the same embedding
    data = uc.sample_data(30, rng=0)
    fit = {"kernel": pk.GaussianKernel(ELL), "input_kernel": pk.GaussianKernel(ELL_U)}
    a, b = (pk.KernelEmbedding(m, **fit).fit(data.X, data.U, data.Y) for m in (model, loaded))
    np.testing.assert_array_equal(b.predict(X, U), a.predict(X, U))


def test_the_file_is_pickle_free_versioned_npz_with_readable_metadata(data, tmp_path):
    emb = _fit(data, "low_rank_fallback")
    path = emb.save(tmp_path / "e.npz")
    assert path == tmp_path / "e.npz" and path.exists()
    with np.load(path, allow_pickle=False) as archive:  # every member reads without pickle
        members = {name: archive[name] for name in archive.files}
    assert all(value.dtype != object for value in members.values())
    header = json.loads(str(members["pikempc"][()]))
    assert header["format"] == "pikempc" and header["format_version"] == FORMAT_VERSION == 1
    assert header["library_version"] == pk.__version__ and header["class"] == "KernelEmbedding"
    summary = header["content"]["summary"]
    assert summary["representation"] == "low_rank" and summary["fallback"] is True and summary["form"] == "residual"
    assert (summary["n_states"], summary["n_inputs"], summary["n_outputs"]) == (3, 2, 3)
    assert summary["hyperparameters"] == {"first__length_scale": ELL, "second__length_scale": ELL_U}
    assert summary["regularization"] == LAM
    assert header["content"]["prior"]["kind"] == "DiscreteModel"
    assert header["content"]["params"]["rank"] == 25 and header["content"]["params"]["kernel"]["__kernel__"] == "GaussianKernel"
    assert set(header["arrays"]) == set(members) - {"pikempc"}


def test_a_numeric_prior_needs_the_opt_in_to_save_and_prior_to_load(data, tmp_path):
    emb = _fit(data, "numeric_prior")
    with pytest.raises(pk.ValidationError, match="allow_unstored_prior=True"):
        emb.save(tmp_path / "e.npz")
    assert not (tmp_path / "e.npz").exists()
    path = emb.save(tmp_path / "e.npz", allow_unstored_prior=True)
    with pytest.raises(pk.ValidationError, match=r"saved without its prior.*load\(path, prior=\.\.\.\)"):
        pk.load(path)
    _assert_same(emb, pk.load(path, prior=_numeric_prior), data)
    stored = _fit(data, "exact").save(tmp_path / "stored.npz")
    with pytest.raises(pk.ValidationError, match="stores its prior"):
        pk.load(stored, prior=_numeric_prior)


def test_an_unfitted_embedding_and_other_objects_are_refused(tmp_path):
    with pytest.raises(pk.NotFittedError, match="not fitted"):
        pk.KernelEmbedding(uc.prior_model()).save(tmp_path / "e.npz")
    with pytest.raises(TypeError, match="KernelEmbedding or a DiscreteModel"):
        pk.save({"a": 1}, tmp_path / "e.npz")
    assert not (tmp_path / "e.npz").exists()


def _rewrite_header(path, change):
    with np.load(path, allow_pickle=False) as archive:
        members = {name: archive[name] for name in archive.files}
    header = json.loads(str(members["pikempc"][()]))
    change(header)
    members["pikempc"] = np.array(json.dumps(header))
    with open(path, "wb") as stream:
        np.savez(stream, **members)


def test_a_newer_format_version_is_rejected(data, tmp_path):
    path = _fit(data, "exact").save(tmp_path / "e.npz")
    _rewrite_header(path, lambda h: h.update(format_version=FORMAT_VERSION + 1, library_version="9.0"))
    with pytest.raises(pk.FileFormatError, match=rf"format version {FORMAT_VERSION + 1} \(by pikempc 9.0\).*up to {FORMAT_VERSION}: upgrade pikempc"):
        pk.load(path)


def test_corrupted_and_truncated_files_are_rejected(data, tmp_path):
    path = _fit(data, "exact_fallback").save(tmp_path / "e.npz")
    raw = path.read_bytes()
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(pk.FileFormatError, match="corrupted or truncated"):
        pk.load(truncated)
    with zipfile.ZipFile(path) as archive:  # flip one byte inside the largest array's data
        info = max(archive.infolist(), key=lambda i: i.file_size)
    at = info.header_offset + 30 + len(info.filename) + len(info.extra) + info.file_size // 2
    flipped = bytearray(raw)
    flipped[at] ^= 0xFF
    corrupted = tmp_path / "corrupted.npz"
    corrupted.write_bytes(bytes(flipped))
    with pytest.raises(pk.FileFormatError, match="corrupted"):
        pk.load(corrupted)
    # consistent archive, inconsistent contents: a member missing, a member of the wrong shape
    _rewrite_header(path, lambda h: h["content"]["fitted"]["representation_"]["arrays"].append("missing"))
    with pytest.raises(pk.FileFormatError, match="corrupted pikempc file: inconsistent contents"):
        pk.load(path)
    path = _fit(data, "exact").save(tmp_path / "e.npz")
    _rewrite_header(path, lambda h: h["arrays"]["embedding/fitted/coef_"].update(shape=[1, 1]))
    with pytest.raises(pk.FileFormatError, match="member embedding/fitted/coef_"):
        pk.load(path)


def test_files_that_are_not_pikempc_files_are_rejected(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    npy = tmp_path / "array.npy"
    np.save(npy, np.zeros(3))
    npz = tmp_path / "other.npz"
    np.savez(npz, a=np.zeros(3))
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, pikempc=np.array(json.dumps({"format": "something-else"})))
    for path in (text, npy):
        with pytest.raises(pk.FileFormatError, match="not a pikempc file .not a .npz archive"):
            pk.load(path)
    with pytest.raises(pk.FileFormatError, match="not a pikempc file .a .npz archive without pikempc metadata"):
        pk.load(npz)
    with pytest.raises(pk.FileFormatError, match="does not name the pikempc format"):
        pk.load(foreign)
    with pytest.raises(FileNotFoundError):
        pk.load(tmp_path / "missing.npz")


class ShiftedGaussian(pk.GaussianKernel):
    """A user kernel (a subclass: saved by its module and name, given back to load as ``kernels=``)."""


def test_a_custom_kernel_class_is_given_to_load(data, tmp_path):
    emb = pk.KernelEmbedding(uc.prior_model(), kernel=ShiftedGaussian(ELL), input_kernel=pk.GaussianKernel(ELL_U)).fit(data.X, data.U, data.Y)
    path = emb.save(tmp_path / "e.npz")
    with pytest.raises(pk.ValidationError, match=r"kernel class .*:ShiftedGaussian: pass it as load\(path, kernels=\[ShiftedGaussian\]\)"):
        pk.load(path)
    loaded = pk.load(path, kernels=[ShiftedGaussian])
    assert type(loaded.kernel_.first) is ShiftedGaussian
    _assert_same(emb, loaded, data)


def test_save_and_load_are_exported():
    assert {"save", "load", "FileFormatError"} <= set(pk.__all__)
    assert issubclass(pk.FileFormatError, pk.PikempcError)


# ------------------------------------------------------------------------------------------
# everything public pickles
# ------------------------------------------------------------------------------------------
def _pickled(obj):
    return pickle.loads(pickle.dumps(obj))


def test_everything_public_pickles_and_behaves_the_same(data):
    emb = _fit(data, "low_rank_fallback")
    fallback = _fit(data, "exact_fallback")
    X, U = _queries(data)
    for model in (emb, fallback):
        copy = _pickled(model)
        _assert_same(model, copy, data)
        model_u, copy_u = (m.update(data.X[:5] + 0.05, data.U[:5], data.Y[:5]) for m in (model, copy))
        np.testing.assert_array_equal(copy_u.predict(X, U), model_u.predict(X, U))

    cost = pk.TrackingCost([0, 1])
    reference = np.array([0.5, 0.0])
    states = [np.array([-0.6, 0.1, np.pi / 2]), np.array([0.2, -0.3, 0.4])]
    asc = pk.ActionSetController(fallback, actions=uc.action_set((3, 5)), cost=cost, constraints=[pk.chance_constraint(_inside, 0.3)], rng=0)
    _same_steps(asc, _pickled(asc), states, reference)
    low_rank = _fit(data, "low_rank")  # the NLPs below build in about a second on it
    cc = pk.ContinuousController(pk.ActionSetController(low_rank, actions=uc.action_set((3, 5)), cost=cost), box=uc.INPUT_BOX)
    _same_steps(cc, _pickled(cc), states, reference)
    chance = pk.ChanceConstraint(pk.disk(np.zeros(2), 0.3), delta=0.05, sharpness=20.0)
    problem = pk.MPCProblem(low_rank, horizon=3, stage_cost=_stage, n_reference=2, input_box=uc.INPUT_BOX, chance_constraints=[chance])
    problem_copy = _pickled(problem)  # before any controller is built on it
    horizon = np.tile(reference, (3, 1))
    mpc = pk.MPCController(problem)
    _same_steps(mpc, pk.MPCController(problem_copy), states, horizon)
    copy = _pickled(mpc)  # mid-run: the copy continues from the same warm start
    _same_steps(mpc, copy, states, horizon)
    # a controller's copy carries its problem and warm start, not its built NLP (rebuilt on unpickling)
    assert len(pickle.dumps(mpc)) < 2 * len(pickle.dumps(problem)) and len(pickle.dumps(cc)) < 2 * len(pickle.dumps(cc.warm_start))

    box = pk.state_box([-2.0, -2.0, -np.inf], [2.0, 2.0, np.inf], soft=True)
    x = ca.SX.sym("x", 3)
    box_values = [ca.Function("h", [x], [c.function(x)])(np.array([0.5, -2.5, 1.0])) for c in (box, _pickled(box))]
    np.testing.assert_array_equal(np.array(box_values[1]), np.array(box_values[0]))

    result = pk.simulate(uc.true_model(), asc, uc.X0, 4, reference=uc.target(4), rng=0)
    copy = _pickled(result)
    for field in ("time", "states", "inputs", "references", "costs", "fallback", "step_times", "parameters", "support"):
        np.testing.assert_array_equal(getattr(copy, field), getattr(result, field))
    assert copy.status == result.status and len(copy.infos) == len(result.infos)
    assert copy.infos[0].cost == result.infos[0].cost


def test_a_declined_fallback_stays_declined_after_loading(tmp_path, monkeypatch):
    """``fallback="auto"`` that declined (a narrow kernel) is not re-checked by the first update after a load."""
    from pikempc.embedding import fallback

    data = uc.sample_data(120, rng=8)
    emb = pk.KernelEmbedding(uc.prior_model(), kernel=pk.GaussianKernel(0.5), regularization=1e-3).fit(data.X[:100], data.U[:100], data.Y[:100])
    assert emb.fallback_rank_ is None and emb.representation_.fallback_declined
    loaded = _roundtrip(emb, tmp_path)
    assert loaded.representation_.fallback_declined

    def refuse(*args, **kwargs):
        raise AssertionError("the support was recomputed")

    monkeypatch.setattr(fallback.LandmarkSupport, "fit", refuse)
    for model in (emb, loaded):
        model.update(data.X[100:], data.U[100:], data.Y[100:])
    np.testing.assert_array_equal(loaded.predict(data.X[:5], data.U[:5]), emb.predict(data.X[:5], data.U[:5]))
