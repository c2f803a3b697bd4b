import pytest
import torch

from adapt.losses import combine_losses


def test_weighted_sum_and_log():
    ret = torch.tensor(2.0, requires_grad=True)
    dist = torch.tensor(3.0, requires_grad=True)
    total, logged = combine_losses({"ret": ret, "dist": dist}, {"ret": 1.0, "dist": 0.5})
    assert total.item() == 3.5 and logged == {"ret": 2.0, "dist": 3.0, "total": 3.5}
    assert all(type(v) is float for v in logged.values())
    total.backward()
    assert ret.grad.item() == 1.0 and dist.grad.item() == 0.5


def test_names_must_match():
    with pytest.raises(ValueError, match="same losses"):
        combine_losses({"ret": torch.tensor(1.0)}, {"ret": 1.0, "dist": 1.0})


def test_no_terms_is_an_error():
    with pytest.raises(ValueError, match="at least one term"):
        combine_losses({}, {})


def test_a_zero_weight_keeps_the_term_logged_but_out_of_the_gradient():
    ret = torch.tensor(2.0, requires_grad=True)
    dist = torch.tensor(3.0, requires_grad=True)
    total, logged = combine_losses({"ret": ret, "dist": dist}, {"ret": 0.0, "dist": 1.0})
    total.backward()
    assert logged["ret"] == 2.0 and logged["total"] == 3.0 and ret.grad.item() == 0.0 and dist.grad.item() == 1.0
