"""ScaledTanhNormal gives TorchRL's TanhNormal's values bit for bit, faster."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import TanhNormal

from cascade_rl.policy.distribution import ScaledTanhNormal
from cascade_rl.policy.network import make_actor

LOW, HIGH = torch.tensor([-5.0, -0.3]), torch.tensor([5.0, 0.1])


def _params(n=257, seed=0, spread=3.0):
    g = torch.Generator().manual_seed(seed)
    loc = spread * torch.randn(n, 2, generator=g)  # some saturate the tanh
    scale = 0.05 + torch.rand(n, 2, generator=g)
    return loc, scale


def _pair(loc, scale):
    return (TanhNormal(loc, scale, low=LOW, high=HIGH),
            ScaledTanhNormal(loc, scale, LOW, HIGH))


@pytest.mark.parametrize("method", ["rsample_and_log_prob", "sample_and_log_prob"])
def test_sample_and_log_prob_bit_for_bit(method):
    ref, new = _pair(*_params())
    torch.manual_seed(3)
    a_ref, lp_ref = getattr(ref, method)()
    torch.manual_seed(3)
    a_new, lp_new = getattr(new, method)()
    assert torch.equal(a_ref, a_new) and torch.equal(lp_ref, lp_new)
    assert bool(((a_new >= LOW) & (a_new <= HIGH)).all())


def test_samples_log_prob_and_deterministic_bit_for_bit():
    ref, new = _pair(*_params(seed=1))
    torch.manual_seed(5)
    s_ref = ref.sample((3,))
    torch.manual_seed(5)
    s_new = new.sample((3,))
    assert s_new.shape == (3, 257, 2) and torch.equal(s_ref, s_new)
    assert torch.equal(ref.log_prob(s_ref), new.log_prob(s_ref))
    assert torch.equal(ref.deterministic_sample, new.deterministic_sample)
    edge = torch.stack([LOW, HIGH]).expand(257, 2, 2)[:, 0]  # the box's corner: clamped atanh
    assert torch.equal(ref.log_prob(edge), new.log_prob(edge))
    assert torch.isfinite(new.log_prob(edge)).all()


def test_log_prob_gradients_bit_for_bit():
    loc, scale = _params(seed=2)
    action = ScaledTanhNormal(loc, scale, LOW, HIGH).sample()
    grads = []
    for cls, kw in ((TanhNormal, {"low": LOW, "high": HIGH}),
                    (ScaledTanhNormal, {"low": LOW, "high": HIGH})):
        lo, sc = loc.clone().requires_grad_(), scale.clone().requires_grad_()
        cls(lo, sc, **kw).log_prob(action).sum().backward()
        grads.append((lo.grad, sc.grad))
    assert torch.equal(grads[0][0], grads[1][0]) and torch.equal(grads[0][1], grads[1][1])
    # a pathwise sample's gradient too (the squash's safe tanh)
    lo = loc.clone().requires_grad_()
    torch.manual_seed(0)
    TanhNormal(lo, scale, low=LOW, high=HIGH).rsample().sum().backward()
    g_ref = lo.grad
    lo = loc.clone().requires_grad_()
    torch.manual_seed(0)
    ScaledTanhNormal(lo, scale, LOW, HIGH).rsample().sum().backward()
    assert torch.equal(g_ref, lo.grad)


def test_update_takes_a_new_batch_shape():
    d = ScaledTanhNormal(*_params(n=4), LOW, HIGH)
    loc, scale = _params(n=9, seed=4)
    d.update(loc, scale)
    assert d.batch_shape == (9,) and d.sample().shape == (9, 2)
    assert torch.equal(d.log_prob(d.deterministic_sample),
                       ScaledTanhNormal(loc, scale, LOW, HIGH).log_prob(d.deterministic_sample))


def test_bad_box_is_a_named_error():
    with pytest.raises(ValueError, match="high > low"):
        ScaledTanhNormal(torch.zeros(1, 2), torch.ones(1, 2), HIGH, LOW)
    with pytest.raises(RuntimeError, match="ExplorationType.DETERMINISTIC"):
        _ = ScaledTanhNormal(torch.zeros(1, 2), torch.ones(1, 2), LOW, HIGH).mode


def test_make_actor_uses_it_and_matches_tanh_normal():
    actor = make_actor(LOW.tolist(), HIGH.tolist())
    obs = TensorDict({"observation": 4 * torch.randn(32, 4)}, [32])
    dist = actor.get_dist(obs.clone())
    assert isinstance(dist, ScaledTanhNormal)
    with set_exploration_type(ExplorationType.RANDOM):
        torch.manual_seed(7)
        td = actor(obs.clone())
    ref = TanhNormal(dist.loc, dist.scale, low=LOW, high=HIGH)
    torch.manual_seed(7)
    a_ref, lp_ref = ref.rsample_and_log_prob()
    assert torch.equal(td["action"], a_ref) and torch.equal(td["action_log_prob"], lp_ref)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert torch.equal(actor(obs.clone())["action"], ref.deterministic_sample)


def test_tensor_actor_gives_the_modules_values_and_refuses_other_policies():
    from cascade_rl.policy.network import TensorActor

    actor = make_actor(LOW.tolist(), HIGH.tolist())
    obs = 4 * torch.randn(16, 4)
    run = TensorActor(actor)
    for _ in range(2):  # the first call builds the distribution, the second updates it
        loc, scale, dist = run(obs)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            ref = actor(TensorDict({"observation": obs}, [16]))
        assert torch.equal(dist.deterministic_sample, ref["action"])
        assert torch.equal(loc, ref["loc"]) and torch.equal(scale, ref["scale"])
        obs = obs + 1.0
    with pytest.raises(ValueError, match="TensorActor needs a make_actor policy, got Linear"):
        TensorActor(torch.nn.Linear(4, 2))
