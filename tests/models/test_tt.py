"""TTLinear: the TT product against its materialised matrix, gradients, init statistics, sizes."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import pytest
import torch

import mmnet.models.tt
from mmnet.models.tt import TTLinear, chain_orders, factorize, tt_chain_cost

SHAPES = [
    ([4, 5, 6], [3, 4, 5], [1, 3, 2, 1]),
    ([2, 3], [5, 2], [1, 4, 1]),
    ([7], [3], [1, 1]),
    ([3, 1, 4, 2], [2, 3, 1, 6], [1, 2, 3, 2, 1]),
]


@pytest.mark.parametrize(("ins", "outs", "ranks"), SHAPES)
def test_forward_equals_materialised_matrix_in_every_order(ins, outs, ranks):
    torch.manual_seed(0)
    layer = TTLinear(ins, outs, ranks).double()
    with torch.no_grad():
        layer.bias.normal_()
    x = torch.randn(3, 2, math.prod(ins), dtype=torch.float64)
    expected = x @ layer.full_matrix() + layer.bias
    for order in chain_orders(len(ins)):
        layer.order = order
        torch.testing.assert_close(layer(x), expected, rtol=0, atol=1e-10, msg=f"order {order}")


@pytest.mark.parametrize(("ins", "outs", "ranks"), [s for s in SHAPES if len(s[0]) > 1])
def test_core_gradients_from_an_input_without_gradient_are_the_dense_matrixs_in_every_order(ins, outs, ranks):
    """The first two cores' written backward (`_FirstTwoCores`) against autograd through the dense matrix."""
    torch.manual_seed(5)
    layer = TTLinear(ins, outs, ranks).double()
    x = torch.randn(4, math.prod(ins), dtype=torch.float64)
    upstream = torch.randn(4, math.prod(outs), dtype=torch.float64)
    expected = torch.autograd.grad(
        ((x @ layer.full_matrix() + layer.bias) * upstream).sum(), list(layer.cores)
    )
    for order in chain_orders(len(ins)):
        layer.order = order
        got = torch.autograd.grad((layer(x) * upstream).sum(), list(layer.cores))
        for k, (g, e) in enumerate(zip(got, expected, strict=True)):
            torch.testing.assert_close(g, e, rtol=0, atol=1e-10, msg=f"order {order}, core {k}")


def test_the_written_backward_serves_inputs_without_gradient_with_the_same_values(monkeypatch):
    torch.manual_seed(6)
    layer = TTLinear([6, 6, 30, 30], [12, 4, 4, 4], [1, 4, 4, 4, 1])
    x = torch.randn(5, 32400)
    with torch.no_grad():
        expected = layer(x)
    calls = []
    apply = mmnet.models.tt._FirstTwoCores.apply
    monkeypatch.setattr(mmnet.models.tt._FirstTwoCores, "apply", lambda *a: calls.append(1) or apply(*a))
    assert torch.equal(layer(x), expected) and len(calls) == 1
    x.requires_grad_()  # an input that needs its gradient goes through autograd's steps
    layer(x).sum().backward()
    assert len(calls) == 1 and x.grad is not None


def test_full_matrix_entry_is_the_product_of_core_slices():
    torch.manual_seed(1)
    layer = TTLinear([2, 3], [4, 2], [1, 3, 1]).double()
    g1, g2 = layer.cores
    w = layer.full_matrix()
    # row (i1, i2) = i1 * 3 + i2, column (j1, j2) = j1 * 2 + j2: row-major multi-indices
    for i1, i2, j1, j2 in [(0, 0, 0, 0), (1, 2, 3, 1), (0, 1, 2, 0), (1, 0, 1, 1)]:
        entry = (g1[:, i1, j1, :] @ g2[:, i2, j2, :]).squeeze()
        torch.testing.assert_close(w[i1 * 3 + i2, j1 * 2 + j2], entry, rtol=0, atol=1e-12)


def test_chain_orders_are_the_contiguous_growth_orders():
    assert chain_orders(1) == [(0,)]
    orders = chain_orders(4)
    assert len(orders) == len(set(orders)) == 2**3
    assert (0, 1, 2, 3) in orders
    assert (3, 2, 1, 0) in orders
    assert (1, 2, 0, 3) in orders
    assert (0, 2, 1, 3) not in orders
    with pytest.raises(ValueError, match="not next to"):
        tt_chain_cost([2, 3, 4], [2, 3, 4], [1, 2, 2, 1], (0, 2, 1))


def test_the_cheapest_contraction_order_is_chosen():
    for ins, outs, ranks in [*SHAPES, ([2, 90, 90, 2], [18, 6, 6, 6], [1, 4, 4, 4, 1])]:
        layer = TTLinear(ins, outs, ranks)
        costs = [tt_chain_cost(ins, outs, ranks, o) for o in chain_orders(len(ins))]
        assert tt_chain_cost(ins, outs, ranks, layer.order) == min(costs)
    # at the paper's shapes the 90-wide cores go first: starting at a 2-wide end expands the input 12-fold
    assert TTLinear([2, 90, 90, 2], [18, 6, 6, 6], [1, 4, 4, 4, 1]).order[:2] in {(1, 2), (2, 1)}


def test_gradients_reach_every_core_and_the_bias():
    torch.manual_seed(2)
    layer = TTLinear([3, 4, 5], [2, 3, 4], [1, 3, 3, 1])
    layer(torch.randn(6, 60)).square().sum().backward()
    for name, p in layer.named_parameters():
        assert p.grad is not None, name
        assert torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


def test_init_variance_is_glorots():
    ins, outs, ranks = [4, 5, 6], [3, 4, 5], [1, 3, 3, 1]
    m, n = math.prod(ins), math.prod(outs)
    glorot = 2.0 / (m + n)
    torch.manual_seed(3)
    second_moments, means = [], []
    for _ in range(100):
        w = TTLinear(ins, outs, ranks).full_matrix().detach()
        second_moments.append(w.square().mean())
        means.append(w.mean())
    assert torch.stack(second_moments).mean() == pytest.approx(glorot, rel=0.12)
    assert abs(torch.stack(means).mean()) < 0.1 * math.sqrt(glorot)
    dense = torch.nn.init.xavier_normal_(torch.empty(n, m))
    assert dense.var().item() == pytest.approx(glorot, rel=0.1)


def test_paper_input_map_is_over_a_thousand_times_smaller():
    layer = TTLinear([2, 90, 90, 2], [18, 6, 6, 6], [1, 4, 4, 4, 1])
    # 17,472: the figure the paper's public README gives for TT-GRU's input-to-hidden map
    assert layer.num_parameters == 17472
    assert layer.dense_parameters == 32400 * 3 * 1296
    assert layer.dense_parameters / layer.num_parameters >= 1000
    assert sum(p.numel() for p in layer.parameters()) == 17472 + 3888


@pytest.mark.parametrize(
    ("ins", "outs", "ranks", "message"),
    [
        ([2, 3], [2], [1, 2, 1], "as many factors"),
        ([2, 3], [2, 3], [1, 2, 2, 1], "ranks must have length 3"),
        ([2, 3], [2, 3], [2, 2, 1], "start and end with 1"),
        ([2, 0], [2, 3], [1, 2, 1], "in_factors"),
        ([2, 3], [2, 2.5], [1, 2, 1], "out_factors"),
        ([], [], [1], "in_factors"),
    ],
)
def test_bad_arguments_raise_value_error(ins, outs, ranks, message):
    with pytest.raises(ValueError, match=message):
        TTLinear(ins, outs, ranks)


def test_wrong_input_width_names_the_expected_shape():
    with pytest.raises(ValueError, match=r"\[\.\.\., 6\]"):
        TTLinear([2, 3], [2, 2], [1, 2, 1])(torch.randn(4, 5))


@pytest.mark.parametrize(
    ("n", "d", "expected"),
    [
        (32400, 4, [12, 12, 15, 15]),
        (1296, 4, [6, 6, 6, 6]),
        (7, 3, [1, 1, 7]),
        (1, 2, [1, 1]),
        (360, 1, [360]),
    ],
)
def test_factorize_gives_balanced_factors(n, d, expected):
    assert factorize(n, d) == expected


@pytest.mark.parametrize(("n", "d"), [(32400, 3), (3 * 90 * 120, 5), (2**10 * 3, 4), (97 * 89, 2)])
def test_factorize_multiplies_back(n, d):
    factors = factorize(n, d)
    assert len(factors) == d
    assert math.prod(factors) == n
    # no other d-factorisation has a smaller largest factor
    assert max(factors) == min(max(f) for f in _all_factorisations(n, d))


def _all_factorisations(n, d, divisors=None):
    divisors = divisors or [f for f in range(1, n + 1) if n % f == 0]
    if d == 1:
        return [[n]]
    return [
        [f, *rest] for f in divisors if n % f == 0 for rest in _all_factorisations(n // f, d - 1, divisors)
    ]


@pytest.mark.parametrize(("n", "d"), [(0, 2), (12, 0), (2.5, 2)])
def test_factorize_rejects_non_positive_integers(n, d):
    with pytest.raises(ValueError, match="positive integers"):
        factorize(n, d)


def test_models_do_not_import_data_or_lightning():
    root = Path(__file__).resolve().parents[2] / "mmnet" / "models"
    for path in root.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                assert not name.startswith(("mmnet.data", "lightning", "pytorch_lightning")), (path, name)
