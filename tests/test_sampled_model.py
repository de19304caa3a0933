"""The sampling world model draws one plausible outcome, not their mean; validity is judged against the emulator's
draws; the model plugs into DynaDQN by class."""

import copy
import csv
import math
import pickle

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_dyna import DynaDQN, make_atari_vec_env, make_minatar_env
from sb3_dyna.binary_frame_dynamics import SampledDynamics
from sb3_dyna.emulator import Emulator, EmulatorStep, freeway_scoring_outcome, make_emulator
from sb3_dyna.frames import FrameSpec
from sb3_dyna.grey_frame_dynamics import PixelSampledDynamics, discretized_logistic_log_prob
from sb3_dyna.interfaces import ModelState, SimulatedStep
from sb3_dyna.sampled_model import SampledWorldModel
from sb3_dyna.simulators import ValidityJudge
from sb3_dyna.trainer import reinitialise
from sb3_dyna.vector_dynamics import VectorSampledDynamics
from sb3_dyna.visualize import draw_outcomes, imagine_beside_real, rollout_beside_real


def test_the_latent_draws_each_outcome_of_a_coin_flip_where_a_deterministic_model_would_draw_neither():
    """One cell lights up in one of two corners with probability 1/2 each: the mean of the outcomes (either cell
    half on) is a frame the process never produces, and a per-cell threshold of it is the empty frame. Sampled
    frames must be one of the two real outcomes, each about half of the time."""
    th.manual_seed(0)
    model = SampledDynamics(1, 2, height=4, width=4, history=1, n_outcomes=4, hidden=16)
    optimizer = th.optim.Adam(model.parameters(), 3e-3)
    outcomes = th.zeros(2, 1, 4, 4)
    outcomes[0, 0, 0, 0] = outcomes[1, 0, 3, 3] = 1.0
    zeros = th.zeros(64, dtype=th.long)
    for _ in range(400):
        coin = th.randint(0, 2, (64,))
        parts = model.loss(th.zeros(64, 1, 1, 4, 4), zeros, zeros, zeros, outcomes[coin], th.zeros(64), th.zeros(64, dtype=th.bool))
        optimizer.zero_grad()
        parts["loss"].backward()
        optimizer.step()
    frames, rewards, terminated, _ = model.sample(
        th.zeros(2000, 1, 1, 4, 4), zeros[:1].expand(2000), zeros[:1].expand(2000), zeros[:1].expand(2000)
    )
    first = (frames == outcomes[0]).flatten(1).all(1).float().mean().item()
    second = (frames == outcomes[1]).flatten(1).all(1).float().mean().item()
    assert first + second > 0.95  # nearly every draw is a real outcome, none the blurred mean
    assert 0.3 < first < 0.7 and 0.3 < second < 0.7  # each at about its real frequency
    assert (rewards == 0).all() and not terminated.any()
    # the likelihood of a real outcome is about one bit (a fair coin); a frame that never happens is far less likely
    bits = model.log_likelihood_bits(th.zeros(2, 1, 1, 4, 4), zeros[:2], zeros[:2], zeros[:2], outcomes)
    never = model.log_likelihood_bits(th.zeros(1, 1, 1, 4, 4), zeros[:1], zeros[:1], zeros[:1], outcomes.sum(0, keepdim=True))
    assert (bits < 1.6).all() and never.item() > 5.0


def fit_a_ten_frame_timer(time_periods: int, seed: int = 0) -> float:
    """Train a small model on a game whose only change is a cell lit on every step that is a multiple of 10 (MinAtar
    SpaceInvaders' aliens shoot every 10 frames); return how often its drawn frame is the real one on held-out steps."""
    th.manual_seed(seed)
    model = SampledDynamics(1, 1, height=3, width=3, history=1, n_outcomes=2, hidden=16, time_periods=time_periods)
    optimizer = th.optim.Adam(model.parameters(), 3e-3)
    lit = th.zeros(1, 3, 3)
    lit[0, 1, 1] = 1.0
    zeros = th.zeros(64, dtype=th.long)
    generator = th.Generator().manual_seed(seed)
    for _ in range(800):
        steps = th.randint(0, 2000, (64,), generator=generator)
        targets = lit * (steps % 10 == 0).float()[:, None, None, None]
        parts = model.loss(th.zeros(64, 1, 1, 3, 3), zeros, zeros, steps, targets, th.zeros(64), th.zeros(64, dtype=th.bool))
        optimizer.zero_grad()
        parts["loss"].backward()
        optimizer.step()
    steps = th.arange(2000, 3000)  # steps never trained on
    frames, _, _, _ = model.sample(th.zeros(1000, 1, 1, 3, 3), zeros[:1].expand(1000), zeros[:1].expand(1000), steps)
    real = lit * (steps % 10 == 0).float()[:, None, None, None]
    return (frames == real).flatten(1).all(1).float().mean().item()


def test_a_timer_of_ten_frames_is_read_off_the_steps_phases_where_the_bits_show_only_powers_of_two():
    """The bits of the step give its value modulo 2, 4, 8, ..., not modulo 10; the phases of ``time_periods`` do.
    The baseline is the frame that never lights, right on 90% of the steps."""
    with_phases = fit_a_ten_frame_timer(time_periods=12)
    bits_only = fit_a_ten_frame_timer(time_periods=0)
    assert with_phases > 0.99
    assert bits_only < 0.93  # the bits alone: about the never-lit frame's 90%
    with pytest.raises(ValueError, match="time_periods"):
        SampledDynamics(1, 1, height=3, width=3, time_periods=2)


def test_unsure_cells_kept_from_the_newest_frame_draw_a_real_outcome_where_the_modes_draw_none():
    """Each step lights one of ten cells at random (Freeway's score gives each car one of ten trail cells). A model
    that cannot tell which learns each cell at about 1/10, so the per-cell modes draw the empty frame, which never
    happens; with ``keep_unsure`` those cells keep the newest frame's value, its lit cell: one of the ten outcomes.
    Cells the model is sure of are still their modes (a second channel, always off after a step, is off)."""
    th.manual_seed(0)
    model = SampledDynamics(2, 2, height=4, width=4, history=1, n_outcomes=1, hidden=16)
    optimizer = th.optim.Adam(model.parameters(), 3e-3)
    cells = th.arange(10)

    def frames_lit(at: th.Tensor, second_on: bool) -> th.Tensor:
        frame = th.zeros(len(at), 2, 4, 4)
        frame[th.arange(len(at)), 0, cells[at] // 4, cells[at] % 4] = 1.0
        frame[:, 1] = float(second_on)
        return frame

    zeros = th.zeros(64, dtype=th.long)
    for _ in range(300):
        before, after = frames_lit(th.randint(0, 10, (64,)), True), frames_lit(th.randint(0, 10, (64,)), False)
        parts = model.loss(before[:, None], zeros, zeros, zeros, after, th.zeros(64), th.zeros(64, dtype=th.bool))
        optimizer.zero_grad()
        parts["loss"].backward()
        optimizer.step()
    newest = frames_lit(th.randint(0, 10, (500,)), True)
    n = th.zeros(500, dtype=th.long)

    def real_share(keep: float) -> float:
        model.keep_unsure = keep
        drawn = model.sample(newest[:, None], n, n, n).frame
        one_lit = (drawn[:, 0].flatten(1).sum(1) == 1) & (drawn[:, 0].flatten(1)[:, 10:].sum(1) == 0)
        return float((one_lit & (drawn[:, 1].flatten(1).sum(1) == 0)).float().mean())

    assert real_share(0.0) < 0.05
    assert real_share(0.03) > 0.95
    model.keep_unsure = 0.03
    assert th.equal(model.sample(newest[:, None], n, n, n).frame[:, 0], newest[:, 0])  # the newest frame's lit cell
    with pytest.raises(ValueError, match=r"model_kwargs\['keep_unsure'\]=0.5 must be a probability in \[0, 0.5\)"):
        SampledDynamics(2, 2, keep_unsure=0.5)


def test_a_channel_with_one_cell_in_every_real_frame_is_drawn_with_one_cell_where_the_modes_draw_none():
    """The player steps to one of three cells at random (a sticky action, a collision's two ends): a model with one
    outcome learns each cell at about 1/3, so the per-cell modes draw a frame without a player, which the game never
    shows. With ``one_cell`` the player's channel, learned from the training frames as always holding one cell, is
    drawn as its likeliest cell: one of the three. A second channel, with zero or two cells in the real frames, is
    not one of them and keeps its modes; before the model has seen a frame, every channel keeps its modes."""
    th.manual_seed(0)
    model = SampledDynamics(2, 2, height=4, width=4, history=1, n_outcomes=1, hidden=16, one_cell=True)
    untrained = copy.deepcopy(model)
    optimizer = th.optim.Adam(model.parameters(), 3e-3)
    steps_to = th.tensor([[1, 1], [1, 2], [2, 1]])  # the player's three possible next cells

    def next_frames(n: int) -> th.Tensor:
        frame = th.zeros(n, 2, 4, 4)
        at = steps_to[th.randint(0, 3, (n,))]
        frame[th.arange(n), 0, at[:, 0], at[:, 1]] = 1.0
        frame[: n // 2, 1, 3, :2] = 1.0  # the second channel: two cells in half the frames, none in the others
        return frame

    zeros = th.zeros(64, dtype=th.long)
    before = th.zeros(64, 1, 2, 4, 4)
    before[:, 0, 0, 0, 0] = 1.0
    for _ in range(300):
        parts = model.loss(before, zeros, zeros, zeros, next_frames(64), th.zeros(64), th.zeros(64, dtype=th.bool))
        optimizer.zero_grad()
        parts["loss"].backward()
        optimizer.step()
    assert model.single_cell.tolist() == [True, False]
    assert int(model.frames_learned) == 300 * 64

    def drawn(one_cell: bool) -> tuple[th.Tensor, th.Tensor]:
        model.one_cell = one_cell
        draw = model.sample(before, zeros, zeros, zeros)
        return draw.frame, draw.confidence

    (modes, modes_sure), (one, one_sure) = drawn(False), drawn(True)
    assert (modes[:, 0].flatten(1).sum(1) == 0).all()  # the modes: no player at all
    assert (one[:, 0].flatten(1).sum(1) == 1).all()  # one player cell in every draw,
    assert one[:, 0, steps_to[:, 0], steps_to[:, 1]].sum(1).eq(1).all()  # one of the three the game can give
    assert th.equal(one[:, 1], modes[:, 1])  # the second channel as the modes draw it
    # the draw's confidence is the probability of the value drawn in its least sure cell: about 1/3 for the player's
    # cell (min_cell_confidence must not vouch for it), about 2/3 for the modes' empty cells
    assert (one_sure < 0.5).all() and (modes_sure > 0.5).all()
    # saved and loaded with the model; an untrained one draws every channel by its modes
    untrained.load_state_dict(model.state_dict())
    assert untrained.single_cell.tolist() == [True, False]
    fresh = SampledDynamics(2, 2, height=4, width=4, history=1, n_outcomes=1, hidden=16, one_cell=True)
    plain = SampledDynamics(2, 2, height=4, width=4, history=1, n_outcomes=1, hidden=16)
    plain.load_state_dict(fresh.state_dict(), strict=False)
    assert th.equal(fresh.sample(before, zeros, zeros, zeros).frame, plain.sample(before, zeros, zeros, zeros).frame)
    with pytest.raises(ValueError, match=r"model_kwargs\['one_cell'\]=1 must be True or False"):
        SampledDynamics(2, 2, one_cell=1)


def test_event_first_draws_the_events_at_their_calibrated_probabilities_and_the_frames_that_go_with_them():
    """Action 1 collects the cell (reward +1, the episode ends, the frame empties) with probability 0.7, else
    nothing happens (a sticky action); action 0 ends the episode without a reward with probability 0.4 (the cell
    moves to the corner), else nothing. Trained with weights 4 on rewards and 2 on terminations, the event head
    states each at its weight times the odds (reward 2.8 / 3.1 = 0.90; the end without a reward 0.8 / 1.4 = 0.57);
    ``event_first`` draws them at the data's 0.7 and 0.4 once the weights are undone (``calibrated_outcomes``),
    and each drawn frame is its event's."""
    th.manual_seed(0)
    weights = {"reward_weight": 4.0, "termination_weight": 2.0}
    model = SampledDynamics(1, 2, height=4, width=4, history=1, n_outcomes=4, hidden=16, event_first=True, **weights)
    optimizer = th.optim.Adam(model.parameters(), 3e-3)
    cell, corner = th.zeros(1, 1, 4, 4), th.zeros(1, 1, 4, 4)
    cell[0, 0, 1, 2] = corner[0, 0, 3, 3] = 1.0
    n, zeros = 256, th.zeros(256, dtype=th.long)
    for update in range(500):  # large batches, a lower rate at the end: near 1 SGD's noise is amplified in the odds
        if update == 350:
            optimizer.param_groups[0]["lr"] = 3e-4
        actions, chance = th.randint(0, 2, (n,)), th.rand(n)
        collected, ended = (actions == 1) & (chance < 0.7), (actions == 0) & (chance < 0.4)
        next_frames = th.where(collected[:, None, None, None], 0.0, th.where(ended[:, None, None, None], corner, cell))
        states = cell[:, None].expand(n, -1, -1, -1, -1)
        parts = model.loss(states, zeros, actions, zeros, next_frames, collected.float(), collected | ended)
        optimizer.zero_grad()
        parts["loss"].backward()
        optimizer.step()
    draws = 4000
    actions = th.arange(draws) % 2
    inputs = (cell[:, None].expand(draws, -1, -1, -1, -1), zeros[:1].expand(draws), actions, zeros[:1].expand(draws))
    rates = {}
    for calibrated in (False, True):
        model.calibrated_outcomes = calibrated
        frames, rewards, terminated, _ = model.sample(*inputs, generator=th.Generator().manual_seed(1))
        rates[calibrated] = ((rewards[actions == 1] == 1).float().mean().item(), terminated[actions == 0].float().mean().item())
        assert (rewards[actions == 0] != 0).float().mean() < 0.01  # action 0 never scores
        assert (terminated[actions == 1] == (rewards[actions == 1] == 1)).float().mean() > 0.99  # the joint event, as trained
        expected = th.where((rewards == 1)[:, None, None, None], 0.0, th.where(terminated[:, None, None, None], corner, cell))
        # each frame is its event's (the exceptions, 1% here: outcomes whose frame under the rarer event is still learning)
        assert (frames == expected).flatten(1).all(1).float().mean() > 0.98
    assert rates[False][0] > 0.85 and rates[False][1] > 0.5  # the weights moved the head's probabilities ...
    assert abs(rates[True][0] - 0.7) < 0.05 and abs(rates[True][1] - 0.4) < 0.05  # ... undone, the data's rates
    # the likelihood sums over the events: a real outcome costs about -log2 of its probability, a never-seen frame far more
    model.calibrated_outcomes = True
    one = th.ones(2, dtype=th.long)
    bits = model.log_likelihood_bits(inputs[0][:2], zeros[:2], one, zeros[:2], th.cat([th.zeros_like(cell), cell]))
    assert bits[0] < 1.0 and bits[1] < 2.5  # -log2 0.7 = 0.51, -log2 0.3 = 1.74
    assert model.log_likelihood_bits(inputs[0][:1], zeros[:1], one[:1], zeros[:1], corner).item() > 5.0  # action 1 never
    with pytest.raises(ValueError, match="event_first"):
        model.outcome_frames(*(x[:1] for x in inputs))  # the outcomes are an event's: it must be given
    with pytest.raises(ValueError, match=r"model_kwargs\['event_first'\]=1 must be True or False"):
        SampledDynamics(1, 2, height=4, width=4, event_first=1)


def test_the_frame_scorer_starts_at_zero_and_moves_the_prior_by_what_an_outcome_draws():
    """With ``frame_prior`` the prior begins as the trunk's alone (the scorer's last layer is zero); once the scorer
    scores a drawn cell, an outcome that draws more cells gains prior mass over one that draws fewer."""
    th.manual_seed(0)
    plain = SampledDynamics(2, 3, height=5, width=5, history=2, n_outcomes=4, hidden=8)
    th.manual_seed(0)
    scored = SampledDynamics(2, 3, height=5, width=5, history=2, n_outcomes=4, hidden=8, frame_prior=4)
    inputs = (th.randint(0, 2, (6, 2, 2, 5, 5)).float(), th.randint(0, 3, (6,)), th.randint(0, 3, (6,)), th.arange(6))
    (plain_prior, plain_frames), (scored_prior, scored_frames) = plain.outcome_frames(*inputs), scored.outcome_frames(*inputs)
    assert th.equal(plain_frames, scored_frames) and th.allclose(plain_prior, scored_prior)
    assert scored.frame_scorer is not None
    with th.no_grad():  # the scorer adds 1 per drawn cell of channel 0 (its frame conv's centre tap, through the ReLUs)
        scored.scorer_frame.weight.zero_()
        scored.scorer_frame.weight[0, 0, 1, 1] = 1.0
        scored.scorer_context.weight.zero_()
        scored.scorer_context.bias.zero_()
        scored.frame_scorer[1].weight.zero_()
        scored.frame_scorer[1].weight[0, 0] = 1.0
        scored.frame_scorer[1].bias.zero_()
        scored.frame_scorer[-1].weight[0, 0] = 1.0
    moved_prior, _ = scored.outcome_frames(*inputs)
    drawn = (scored_frames[:, :, 0] > 0).flatten(2).sum(2).float()  # (B, K) cells of channel 0 each outcome draws
    assert (drawn.max(1).values > drawn.min(1).values).all()  # the outcomes draw different numbers of cells
    assert th.allclose(moved_prior, (plain_prior + drawn).log_softmax(1), atol=1e-5)


def test_the_vector_latent_draws_each_branch_of_a_fork_where_a_regression_would_draw_their_mean():
    """A state steps to x + 1 or x - 1 with probability 1/2 each: a regression's prediction, x, is valid for neither
    branch (the tolerance is 0.01 + 0.05 |true|). Draws of the Gaussian mixture must land within the tolerance of
    one branch, each about half of the time, and the termination head reads the next state (x > 2 ends)."""
    th.manual_seed(0)
    model = VectorSampledDynamics(1, 2, history=1, n_outcomes=4, hidden=32)
    optimizer = th.optim.Adam(model.parameters(), 3e-3)
    zeros = th.zeros(128, dtype=th.long)
    for _ in range(600):
        x = th.rand(128, 1, 1) * 4 - 2
        branch = th.randint(0, 2, (128, 1)).float() * 2 - 1
        nxt = x[:, 0] + branch
        parts = model.loss(x, zeros, zeros, zeros, nxt, th.zeros(128), nxt[:, 0] > 2)
        optimizer.zero_grad()
        parts["loss"].backward()
        optimizer.step()
    x = th.full((2000, 1, 1), 1.5)
    drawn, rewards, terminated, confidence = model.sample(x, zeros[:1].expand(2000), zeros[:1].expand(2000), zeros[:1].expand(2000))
    assert th.equal(confidence, th.ones(2000))  # a Gaussian's mean has no cells to doubt
    spec = FrameSpec(spaces.Box(-np.inf, np.inf, (1,), np.float32))
    up = spec.frames_match(drawn, th.full((2000, 1), 2.5)).float().mean().item()
    down = spec.frames_match(drawn, th.full((2000, 1), 0.5)).float().mean().item()
    assert up + down > 0.95 and 0.3 < up < 0.7  # real branches, each at about its frequency
    assert not spec.frames_match(x[:, 0], th.full((2000, 1), 2.5)).any()  # the mean of the branches is neither
    is_up = spec.frames_match(drawn, th.full((2000, 1), 2.5))
    assert terminated[is_up].float().mean() > 0.95 and terminated[~is_up].float().mean() < 0.05
    assert (rewards == 0).all()


def test_weighted_heads_decide_at_the_true_probability_once_the_weights_are_undone():
    """Every step ends the episode with probability 0.3 and is rewarded with probability 0.3, whatever the state.
    Trained with weight 10 on those rows, the heads' optimum states them at 10 times their odds (p' = 3 / 3.7 = 0.81),
    so deciding at p' > 1/2 calls every step terminal and rewarded. With the weights undone (``decide(calibrated=
    True)``) the heads' probability is the data's 0.3, and no step is called either."""
    th.manual_seed(0)
    model = VectorSampledDynamics(1, 2, history=1, n_outcomes=1, hidden=32, reward_weight=10.0, termination_weight=10.0)
    optimizer = th.optim.Adam(model.parameters(), 3e-3)
    zeros = th.zeros(256, dtype=th.long)
    for _ in range(400):
        x = th.rand(256, 1, 1) * 2 - 1
        parts = model.loss(x, zeros, zeros, zeros, x[:, 0], (th.rand(256) < 0.3).float(), th.rand(256) < 0.3)
        optimizer.zero_grad()
        parts["loss"].backward()
        optimizer.step()
    x = th.rand(1000, 1) * 2 - 1
    with th.no_grad():
        reward_logits, termination_logit = model.outcome_logits(x, x, zeros[:1].expand(1000), zeros[:1].expand(1000))
    rewards, terminated = model.decide(reward_logits, termination_logit, calibrated=False)
    assert terminated.float().mean() > 0.9 and (rewards == 1).float().mean() > 0.9  # the weights moved the decision
    rewards, terminated = model.decide(reward_logits, termination_logit, calibrated=True)
    assert not terminated.any() and (rewards == 0).all()
    assert abs(th.sigmoid(termination_logit - np.log(10.0)).mean().item() - 0.3) < 0.05  # the data's probability


def check_outcome_reset(model: DynaDQN, log_dir: str, resets_at: set[int]) -> None:
    """
    What ``outcome_reset_interval`` must do to a trained ``model`` (``learn`` run with it): the rounds that reached
    each multiple reset the heads (``resets_at``: their ``dyna/model_updates``) with a finite loss; a reset gives
    the heads the weights of a fresh initialisation (one Adam step from it: each weight within the learning rate)
    and drops their Adam moments, while the frame networks keep every weight and moment.
    """
    with open(f"{log_dir}/progress.csv") as file:
        rows = [row for row in csv.DictReader(file) if row.get("dyna/outcome_reset_loss")]
    assert {int(float(row["dyna/model_updates"])) for row in rows} == resets_at and len(rows) == len(resets_at)
    assert all(np.isfinite(float(row["dyna/outcome_reset_loss"])) for row in rows)
    trainer, world = model.trainer, model.env_model
    heads = world.outcome_modules()
    head_ids = {id(p) for module in heads for p in module.parameters()}
    assert head_ids <= {id(p) for p in trainer.model_optimizer.state}  # G's steps since the last reset moved them
    frames_before = {id(p): p.detach().clone() for p in world.parameters() if id(p) not in head_ids}
    moments_before = {id(p): state["exp_avg"].clone() for p, state in trainer.model_optimizer.state.items()}
    trained = [p.detach().clone() for module in heads for p in module.parameters()]
    fresh_modules = copy.deepcopy(heads)
    th.manual_seed(123)
    reinitialise(fresh_modules)
    fresh = [p.detach() for module in fresh_modules for p in module.parameters()]
    th.manual_seed(123)
    trainer.reset_outcome_heads(1, 32, 1e-3, np.random.default_rng(0))
    after = [p.detach() for module in heads for p in module.parameters()]
    assert max((a - f).abs().max().item() for a, f in zip(after, fresh, strict=True)) <= 1.001e-3  # Adam's first step: lr
    assert max((t - f).abs().max().item() for t, f in zip(trained, fresh, strict=True)) > 0.01  # what a reset undoes
    assert all(th.equal(p, frames_before[id(p)]) for p in world.parameters() if id(p) not in head_ids)
    kept = {id(p): state for p, state in trainer.model_optimizer.state.items()}
    assert not head_ids & set(kept) and set(frames_before) <= set(kept)
    assert all(th.equal(kept[i]["exp_avg"], moments_before[i]) for i in frames_before)


def test_outcome_heads_on_batches_of_their_own_learn_the_rewards_a_small_batch_misses():
    """With ``outcome_batch_size`` the heads also learn on one-step windows drawn apart from the model's batch. On
    2,000 steps of Breakout's random play (75 rewarded), 150 updates of 4 windows each leave the heads' reward
    probability on the rewarded rows near a coin's, and where it lands depends on which few batches held one (a
    rewarded row comes once in seven batches); with 128 windows of their own the same 150 updates put it near 0.9
    on every draw of the batches. All runs start from the same weights."""
    th.set_num_threads(1)
    kwargs = dict(
        seed=0,
        learning_starts=100,
        model_class="sampled",
        model_kwargs={"hidden": 16},
        model_training_kwargs={"learning_starts": 10**6},  # no round: the buffer fills, the model stays as built
        use_validator=False,
        planning_freq=10**6,
    )
    model = DynaDQN("MinAtarPolicy", make_minatar_env("MinAtar/Breakout-v1", seed=0), **kwargs)
    model.learn(2000)
    buffer, world, trainer = model.recent_buffer, model.env_model, model.trainer
    stored = buffer.steps[:, 0] >= 0
    newest = th.as_tensor(model.frame_spec.newest(buffer.obs[stored, 0])).float()
    inputs = (newest, th.as_tensor(buffer.next_frames[stored, 0]).float(), th.as_tensor(buffer.actions[stored, 0]))
    steps = th.as_tensor(buffer.episode_steps[stored, 0])
    rewarded = th.as_tensor(buffer.rewards[stored, 0]) != 0
    assert 40 <= int(rewarded.sum()) <= 120
    weights, moments = copy.deepcopy(world.state_dict()), copy.deepcopy(trainer.model_optimizer.state_dict())

    def reward_probability(outcome_batch_size: int | None, seed: int) -> float:
        """The heads' mean probability of the +1 class on the rewarded rows after 150 updates."""
        world.load_state_dict(weights)
        trainer.model_optimizer.load_state_dict(copy.deepcopy(moments))
        th.manual_seed(0)
        trainer.train_model(150, 4, 1, 2e-4, np.random.default_rng(seed), outcome_batch_size=outcome_batch_size)
        with th.no_grad():
            reward_logits, _ = world.dynamics.outcome_logits(*inputs, steps)
        return float(reward_logits.softmax(-1)[rewarded, 2].mean())

    alone = [reward_probability(None, seed) for seed in range(3)]
    apart = [reward_probability(128, seed) for seed in range(3)]
    assert np.mean(alone) < 0.6
    assert min(apart) > 0.8
    with pytest.raises(
        ValueError, match=r"outcome_batch_size'\]=128 trains the model's outcome heads on batches of their own, and EnvironmentModel"
    ):
        DynaDQN("MlpPolicy", "CartPole-v1", model_outcome_head="bottleneck", model_training_kwargs={"outcome_batch_size": 128})


def test_reset_outcome_heads_unlearns_what_they_were_taught_and_leaves_the_frames_alone(tmp_path, memory_logger):
    """``outcome_reset_interval`` resets the sampling model's heads once per that many model updates
    (``check_outcome_reset``). Heads taught that every step of Breakout's random play scores (its rewards set to +1
    in the recent buffer) call a reward on nearly every real transition; reset and retrained on the true rewards,
    they call one on almost none of the unrewarded transitions. The setting survives save/load; a model without
    heads apart is refused."""
    kwargs = dict(
        seed=0,
        learning_starts=200,
        model_class="sampled",
        model_kwargs={"hidden": 16},
        model_training_kwargs={
            "learning_starts": 200,
            "train_freq": 200,
            "gradient_steps": 30,
            "outcome_reset_interval": 60,
            "outcome_reset_updates": 20,
        },
        use_validator=False,
        planning_freq=400,
        n_rollouts=8,
        planning_horizon=1,
    )
    model = DynaDQN("MinAtarPolicy", make_minatar_env("MinAtar/Breakout-v1", seed=0), **kwargs)
    model.set_logger(memory_logger)
    model.learn(1400)  # rounds at 200, ..., 1400, 30 updates each: the 60th, 120th, 180th reached in rounds 2, 4, 6
    check_outcome_reset(model, memory_logger.get_dir(), {60, 120, 180})
    trainer, world, rng = model.trainer, model.env_model, np.random.default_rng(0)
    buffer = model.recent_buffer
    w = trainer._tensors(buffer.sample(1000, 1, rng, "all", context_frames=world.context_frames))
    quiet = w.rewards[:, 0] == 0
    assert quiet.sum() > 900  # random play seldom scores

    def false_calls() -> float:
        with th.no_grad():
            logits = world.dynamics.outcome_logits(w.obs.float(), w.next_frames[:, 0].float(), w.actions[:, 0], w.episode_steps)
        reward, _ = world.dynamics.decide(*logits)
        return (reward[quiet] != 0).float().mean().item()

    true_rewards = buffer.rewards.copy()
    buffer.rewards[:] = 1.0
    trainer.reset_outcome_heads(300, 32, 1e-3, rng)
    assert false_calls() > 0.9  # taught that everything scores
    buffer.rewards[:] = true_rewards
    stats = trainer.reset_outcome_heads(200, 32, 1e-3, rng)
    assert false_calls() < 0.02 and stats is not None and stats["skipped_steps"] == 0
    model.save(tmp_path / "reset.zip")
    loaded = DynaDQN.load(tmp_path / "reset.zip")
    assert loaded.settings.model_training.outcome_reset_interval == 60
    with pytest.raises(ValueError, match=r"outcome_reset_interval'\]=60 re-initialises .* SampledWorldModel .* has none apart"):
        DynaDQN("MinAtarPolicy", make_minatar_env("MinAtar/Breakout-v1"), **{**kwargs, "model_kwargs": {"event_first": True}})


def test_reset_outcome_heads_of_the_default_model_resets_its_transition_outcome(memory_logger):
    """The default model's ``TransitionOutcome`` (the outcome read from the frames: the default for state vectors)
    is reset the same way, by its own loss (``EnvironmentModel.outcome_loss``)."""
    model = DynaDQN(
        "MlpPolicy",
        "CartPole-v1",
        seed=0,
        learning_starts=100,
        model_training_kwargs={"learning_starts": 100, "train_freq": 100, "gradient_steps": 10, "outcome_reset_interval": 25},
        planning_freq=200,
        n_rollouts=8,
        planning_horizon=2,
    )
    model.set_logger(memory_logger)
    model.learn(700)  # rounds at 100, ..., 700, 10 updates each: the 25th, 50th reached in rounds 3 and 5
    assert model.env_model.outcome_modules() == [model.env_model.outcome]
    check_outcome_reset(model, memory_logger.get_dir(), {30, 50})


def random_play_snapshots(env_id: str, n: int, seed: int = 0):
    """n (snapshot, observation) pairs of uniform random play, one every third step, and an action for each."""
    env = make_minatar_env(env_id, seed=seed)
    emulator = make_emulator(env)
    rng = np.random.default_rng(seed)
    obs = env.reset()
    snapshots, observations = [], []
    while len(snapshots) < n:
        if rng.random() < 1 / 3:
            snapshots.append(emulator.snapshot(0))
            observations.append(obs[0])
        obs, _, _, _ = env.step(rng.integers(env.action_space.n, size=1))
    return env, emulator, snapshots, np.stack(observations), rng.integers(env.action_space.n, size=n)


def as_step(frames, rewards, terminated) -> SimulatedStep:
    n = len(rewards)
    state = ModelState(th.as_tensor(frames), th.zeros(n, 0))
    return SimulatedStep(
        th.as_tensor(frames), th.as_tensor(rewards).clamp(-1, 1), th.as_tensor(terminated), th.ones(n, dtype=th.bool), state
    )


def test_validity_accepts_every_outcome_the_game_can_draw_and_exactness_only_its_own_future():
    """SpaceInvaders draws nothing but sticky actions (at most two outcomes per step): the outcome of another draw
    is always valid against 64 draws, not always exact against the game's own future; a frame with one cell
    flipped is never valid; after a valid step the judge's game is the draw that matched."""
    env, emulator, snapshots, observations, actions = random_play_snapshots("MinAtar/SpaceInvaders-v1", 150)
    spec = FrameSpec(env.observation_space)
    others = [emulator.redraw(snapshot, 10_000 + i) for i, snapshot in enumerate(snapshots)]
    drawn = emulator.step(others, actions)
    verdicts = {}
    for draws in (1, 64):
        judge = ValidityJudge(emulator, spec, draws)
        judge.start(th.as_tensor(observations), th.zeros(len(actions), 0), snapshots)
        valid, real = judge.judge(th.as_tensor(actions), as_step(drawn.frames, drawn.rewards, drawn.terminated))
        verdicts[draws] = valid.numpy()
        if draws == 64:
            assert all((game.state().transpose(2, 0, 1) == frame).all() for game, frame in zip(judge.games, drawn.frames, strict=True))
            assert (real.frame.numpy() == drawn.frames).all()
    assert verdicts[64].all()
    assert 0 < (~verdicts[1]).sum() < 0.5 * len(actions)  # sticky actions changed some outcomes, not most
    flipped = drawn.frames.copy()
    flipped[:, 0, 0, 0] ^= 1
    judge = ValidityJudge(emulator, spec, 64)
    judge.start(th.as_tensor(observations), th.zeros(len(actions), 0), snapshots)
    valid, _ = judge.judge(th.as_tensor(actions), as_step(flipped, drawn.rewards, drawn.terminated))
    assert not valid.any() and judge.exhausted == len(actions)
    # a reward the step did not give makes it invalid even with the right frame
    judge = ValidityJudge(emulator, spec, 64)
    judge.start(th.as_tensor(observations), th.zeros(len(actions), 0), snapshots)
    valid, _ = judge.judge(th.as_tensor(actions), as_step(drawn.frames, 1.0 - np.abs(drawn.rewards), drawn.terminated))
    assert not valid.any()


def test_the_judges_array_compare_of_binary_frames_is_frames_match():
    """``ValidityJudge.frame_matches`` compares binary frames as arrays (the judge's hot loop); it must say what
    ``FrameSpec.frames_match`` says, whatever storage dtype the model's frames come in, for the same frame, a frame
    with one cell flipped, and an empty one."""
    env, emulator, snapshots, _, actions = random_play_snapshots("MinAtar/Asterix-v1", 20)
    spec = FrameSpec(env.observation_space)
    judge = ValidityJudge(emulator, spec, 64)
    drawn = emulator.step([emulator.restore(s) for s in snapshots], actions).frames
    flipped = drawn.copy()
    flipped[:, 1, 3, 4] ^= 1
    for candidates in (drawn, flipped, np.zeros_like(drawn), 2 * drawn):
        for dtype in (th.uint8, th.bool, th.float32):
            predicted = th.as_tensor(candidates).to(dtype)
            expected = spec.frames_match(predicted, th.as_tensor(drawn)).tolist()
            assert [judge.frame_matches(p.numpy(), d) for p, d in zip(predicted, drawn, strict=True)] == expected
    assert spec.frames_match(th.as_tensor(flipped), th.as_tensor(drawn)).sum() == 0


def test_freeways_rewarded_step_is_judged_by_its_known_support_and_the_game_goes_on_from_the_drawn_cars():
    """Freeway's rewarded step redraws all eight cars (10^8 frames; 64 draws almost never meet a given one). The
    judge knows that support (``MinAtarEmulator.alike``): another draw's frame of the same step is valid, its game
    then moves the cars as the game with those speeds does; frames outside the support (a trail two cells from its
    car, a car moved, a trail missing, the chicken not back at the bottom) are not."""
    env = make_minatar_env("MinAtar/Freeway-v1", seed=0)
    emulator = make_emulator(env)
    spec = FrameSpec(env.observation_space)
    up = int(np.flatnonzero(emulator.action_set == 2)[0])  # MinAtar's action_map: "u" is 2
    game = emulator.restore(emulator.snapshot(0))
    game.env.pos, game.env.move_timer, game.last_action = 1, 0, 2  # one row below the top, free to move, sticky "u"
    snapshot = emulator.capture(game)
    actions = np.array([up])
    own = emulator.step([emulator.restore(snapshot)], actions)
    assert own.rewards[0] == 1.0
    others = [emulator.redraw(snapshot, seed) for seed in range(1, 4)]
    drawn = emulator.step(others, np.repeat(actions, 3))
    assert all(not np.array_equal(frame, own.frames[0]) for frame in drawn.frames)  # other cars' speeds
    assert freeway_scoring_outcome(emulator.restore(snapshot), own.frames[0]) is None  # not after a rewarded step yet

    def judged(frame: np.ndarray) -> tuple[bool, ValidityJudge]:
        judge = ValidityJudge(emulator, spec, 64)
        judge.start(th.as_tensor(own.frames), th.zeros(1, 0), [snapshot])
        valid, real = judge.judge(th.as_tensor(actions), as_step(frame[None], np.ones(1, np.float32), np.zeros(1, bool)))
        if valid[0]:
            assert np.array_equal(real.frame[0].numpy(), frame)
        return bool(valid[0]), judge

    for other, frame in zip(others, drawn.frames, strict=True):
        valid, judge = judged(frame)
        assert valid
        mine = judge.games[0]
        mine.sticky_action_prob = other.sticky_action_prob = 0.0
        for _ in range(12):  # standing still: the cars move on their drawn countdowns, the same in both games
            assert np.array_equal(emulator.step([mine], np.array([0])).frames, emulator.step([other], np.array([0])).frames)
    frame = drawn.frames[0]
    row = 3
    car_x = int(np.flatnonzero(frame[1, row])[0])
    far = frame.copy()
    speed, column = (int(v[0]) for v in np.nonzero(far[2:7, row]))
    far[2 + speed, row, column] = 0
    far[2 + speed, row, (car_x + 3) % 10] = 1  # the trail two cells away from its car
    moved = frame.copy()
    moved[1, row, car_x], moved[1, row, (car_x + 5) % 10] = 0, 1
    missing = frame.copy()
    missing[2:7, row] = 0
    chicken = frame.copy()
    chicken[0, 9, 4], chicken[0, 5, 4] = 0, 1
    for wrong in (far, moved, missing, chicken):
        valid, judge = judged(wrong)
        assert not valid
        assert judge.exhausted == judge.unseen == 0  # the support is known: no draws spent, no mass called unseen
    # the emulator's own answers: a wrong frame after the rewarded step leaves the game as it was; after a step
    # without a reward it knows no support
    after = emulator.restore(snapshot)
    emulator.step([after], actions)
    shown = after.state().copy()
    assert emulator.alike(after, 1.0, far) == (True, None)
    assert np.array_equal(after.state(), shown)
    quiet = emulator.restore(snapshot)
    quiet.env.pos = 5
    emulator.step([quiet], np.array([0]))
    assert emulator.alike(quiet, 0.0, frame) == (False, None)
    # the own future not a score (a sticky "no-op"): a later draw is, and its known support decides
    game.sticky_action_prob, game.last_action = 0.9, 0
    for k in range(100):
        game.random = game.env.random = np.random.RandomState(np.random.PCG64(k))
        if emulator.step([emulator.restore(emulator.capture(game))], actions).rewards[0] == 0:
            break
    snapshot = emulator.capture(game)
    assert emulator.step([emulator.restore(snapshot)], actions).rewards[0] == 0
    valid, judge = judged(frame)
    assert valid and judge.exhausted == 0
    assert np.array_equal(judge.games[0].state().transpose(2, 0, 1), frame)  # the judge goes on from that draw
    # the same frame as a step without a reward is not the rewarded step's outcome
    judge = ValidityJudge(emulator, spec, 64)
    judge.start(th.as_tensor(own.frames), th.zeros(1, 0), [snapshot])
    assert not judge.judge(th.as_tensor(actions), as_step(frame[None], np.zeros(1, np.float32), np.zeros(1, bool)))[0][0]


def test_a_redraw_of_the_last_capture_is_the_redraw_of_its_snapshot_and_capturing_leaves_the_game_as_it_was():
    """``MinAtarEmulator`` keeps the last captured game without its generator for the redraws of that snapshot: a
    redraw from it steps exactly as the snapshot loaded whole with a fresh generator of the same seed; a redraw of an
    earlier snapshot after a later capture is that earlier game's (the kept game is not reused for it); different
    seeds reach more than one outcome where Asterix spawns at random; and the captured game's own future is the one
    its snapshot restores to (capture put its generator back)."""
    _, emulator, snapshots, _, actions = random_play_snapshots("MinAtar/Asterix-v1", 60)

    def reference(snapshot: bytes, seed: int):  # the snapshot loaded whole, its generator replaced
        game = pickle.loads(snapshot)
        game.random = game.env.random = np.random.RandomState(np.random.PCG64(seed))
        return game

    def same(a, b) -> bool:
        return bool((a.frames == b.frames).all() and a.rewards[0] == b.rewards[0] and a.terminated[0] == b.terminated[0])

    outcomes, captured = set(), []
    for snapshot, action in zip(snapshots, actions, strict=True):
        game = emulator.restore(snapshot)
        captured.append(emulator.capture(game))
        drawn = [emulator.step([emulator.redraw(captured[-1], seed)], action[None]) for seed in range(8)]
        assert all(same(d, emulator.step([reference(captured[-1], seed)], action[None])) for seed, d in enumerate(drawn))
        outcomes.add(len({step.frames.tobytes() for step in drawn}))
        own = emulator.step([game], action[None])
        assert same(own, emulator.step([emulator.restore(captured[-1])], action[None]))
    assert max(outcomes) > 1
    earlier = captured[0]  # not the last capture any more
    first = emulator.step([emulator.redraw(earlier, 3)], actions[:1])
    assert same(first, emulator.step([reference(earlier, 3)], actions[:1]))
    assert not np.array_equal(emulator.redraw(earlier, 3).state(), emulator.redraw(captured[-1], 3).state())


@pytest.mark.parametrize("mean, log_scale", [(0.01, -3.0), (0.99, -5.0), (-1.2, -1.0), (0.3, -7.0), (0.5, 1.0)])
def test_the_discretised_logistic_is_a_distribution_over_the_256_grey_levels_with_its_mode_at_the_location(mean, log_scale):
    """The levels' probabilities are the logistic's mass on each level's bin (the end levels take the tails), as
    differences of its CDF in float64; summed they are 1, sharp or wide, inside or past the scale's ends; and the
    draw of PixelSampledDynamics, the level the location falls in, is the likeliest of the inner levels."""
    levels = th.arange(256, dtype=th.float64)
    log_p = discretized_logistic_log_prob(levels, th.tensor(mean, dtype=th.float64), th.tensor(log_scale, dtype=th.float64))
    x, s = levels / 127.5 - 1.0, math.exp(log_scale)
    upper, lower = (x + 1 / 255 - mean) / s, (x - 1 / 255 - mean) / s
    # the CDF's difference taken on the side where both values are small (no cancellation near 1)
    inner = th.where(x > mean, th.sigmoid(-lower) - th.sigmoid(-upper), th.sigmoid(upper) - th.sigmoid(lower))
    exact = th.where(levels == 0, th.sigmoid(upper), th.where(levels == 255, th.sigmoid(-lower), inner))
    held = exact > 1e-300  # beyond, float64 rounds the probability to 0 and the log-space mass is all there is
    assert th.allclose(log_p.exp()[held], exact[held], rtol=1e-9)
    assert log_p.exp().sum().item() == pytest.approx(1.0, abs=1e-9)
    level = int(PixelSampledDynamics._mode(th.tensor(mean)).item())
    if 0 < level < 255 and log_scale < 0:  # at a scale wider than the range the inner levels nearly tie
        assert log_p[1:255].argmax().item() + 1 == level


def moving_block(rows: th.Tensor, cols: th.Tensor, size: int = 16) -> th.Tensor:
    """Grey frames ``(n, 1, size, size)``: background level 30, a 2 x 2 block at level 220 at (row, col)."""
    frames = th.full((len(rows), 1, size, size), 30, dtype=th.uint8)
    for dr in (0, 1):
        for dc in (0, 1):
            frames[th.arange(len(rows)), 0, rows + dr, cols + dc] = 220
    return frames


@pytest.mark.slow
def test_the_grey_frame_model_draws_either_move_of_a_block_that_moves_left_or_right_at_random():
    """A 2 x 2 block on 16 x 16 grey frames moves one column left or right at random (and a row down when the action
    is 1): the mean of the two next frames, what a deterministic model predicts, is never a frame the game makes, nor
    is the last frame. After 3,500 updates of 64 the grey-frame model's draws are one of the two real next frames
    (within the pixel tolerance) on at least 75% of fresh states (85% and 94% on two seeds when it was built), each
    move drawn 30-70% of the time."""
    th.manual_seed(1)
    data = th.Generator().manual_seed(2)

    def transitions(n: int):
        rows, cols = th.randint(0, 14, (n,), generator=data), th.randint(1, 14, (n,), generator=data)
        actions, moves = th.randint(0, 2, (n,), generator=data), th.randint(0, 2, (n,), generator=data) * 2 - 1
        return moving_block(rows, cols)[:, None], actions, moving_block(rows + actions, cols + moves), rows, cols

    model = PixelSampledDynamics(1, 2, 16, 16, history=1, hidden=16, time_bits=0)
    optimizer = th.optim.Adam(model.parameters(), 1e-3)
    no_event = th.zeros(64, dtype=th.bool)
    for _ in range(3500):
        frames, actions, next_frames, _, _ = transitions(64)
        loss = model.loss(frames, actions, actions, th.zeros(64), next_frames, th.zeros(64), no_event)["loss"]
        optimizer.zero_grad()
        loss.backward()
        th.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
        optimizer.step()
    frames, actions, _, rows, cols = transitions(512)
    drawn = model.sample(frames, actions, actions, th.zeros(512)).frame.to(th.uint8)
    spec = FrameSpec(spaces.Box(0, 255, (1, 16, 16), np.uint8))
    right, left = (spec.frames_match(drawn, moving_block(rows + actions, cols + move)) for move in (1, -1))
    valid = right | left
    assert valid.float().mean() >= 0.75
    assert 0.3 <= right.float().sum() / valid.float().sum() <= 0.7
    mean_frame = (moving_block(rows + actions, cols + 1).float() + moving_block(rows + actions, cols - 1).float()) / 2
    assert not (
        spec.frames_match(mean_frame, moving_block(rows + actions, cols + 1)).any()
        or spec.frames_match(frames[:, 0], moving_block(rows + actions, cols + 1)).any()
    )


def test_dynadqn_plans_on_stacked_grey_atari_frames_with_the_sampling_model(memory_logger):
    """On Pong's four stacked 84 x 84 grey frames the sampling model reads its history beside the stack, draws grey
    frames, and each imagined row's next observation is its stack shifted by the drawn frame; validity is
    exactness there (ALE cannot redraw its random numbers)."""
    env = make_atari_vec_env("PongNoFrameskip-v4", seed=0)
    model = DynaDQN(
        "CnnPolicy",
        env,
        seed=0,
        learning_starts=100,
        buffer_size=2000,
        model_class="sampled",
        model_kwargs={"history": 2, "hidden": 8, "n_outcomes": 2},
        model_training_kwargs={"learning_starts": 100, "train_freq": 100, "gradient_steps": 4},
        use_validator=False,  # every drawn step injected: the rows' layout is what is checked
        planning_freq=100,
        n_rollouts=8,
        planning_horizon=2,
        ground_truth_metrics=True,
    )
    model.set_logger(memory_logger)
    model.learn(300)
    assert isinstance(model.env_model.dynamics, PixelSampledDynamics) and model.env_model.context_frames == 1
    assert model.n_model_updates == 4 * 3 and model.n_imagined > 0  # rounds at 100, 200, 300
    imagined = model.replay_buffer.stored_imagined()
    assert len(imagined.obs) == model.n_imagined and imagined.obs.shape[1:] == (4, 84, 84)
    assert np.array_equal(imagined.next_obs[:, :3], imagined.obs[:, 1:])  # each stack shifted by the drawn frame
    totals = model.diagnostics.validator_truth_totals  # each injected row judged against the console's own step
    assert totals["injected"] == model.n_imagined
    with pytest.raises(ValueError, match=r"min_cell_confidence'\]=0.99: on grey frames a pixel's drawn level is at most 0.973 sure"):
        SampledWorldModel(FrameSpec(spaces.Box(0, 255, (4, 84, 84), np.uint8), n_stack=4), 6, min_cell_confidence=0.99)


@pytest.mark.parametrize("variant", [{}, {"frame_prior": 8}, {"event_first": True}], ids=["default", "frame_prior", "event_first"])
def test_dynadqn_plans_with_the_sampling_model_and_judges_it_by_validity(tmp_path, memory_logger, variant):
    """The model plugs in by class: it trains on windows with their history, plans from the recent buffer's starts,
    its rows are judged valid against 64 draws (logged as dyna/imagined_valid_fraction), and it saves and loads,
    with the prior's frame scorer (``frame_prior``) trained from its zero start and kept, or its events drawn first."""
    kwargs = dict(
        seed=0,
        learning_starts=200,
        buffer_size=5000,
        model_class=SampledWorldModel,
        model_kwargs={"history": 3, "hidden": 16, **variant},
        model_training_kwargs={"learning_starts": 200, "train_freq": 200, "gradient_steps": 60, "learning_rate": 2e-3},
        validator_training_kwargs={"gradient_steps": 5},
        use_validator=False,
        planning_freq=200,
        n_rollouts=16,
        planning_horizon=2,
        ground_truth_metrics=True,
        planner_kwargs={"ground_truth_draws": 64},
    )
    model = DynaDQN("MinAtarPolicy", make_minatar_env("MinAtar/Breakout-v1", seed=0), **kwargs)
    model.set_logger(memory_logger)
    model.learn(1200)
    assert model.env_model.context_frames == 2 and model.n_model_updates == 60 * 6  # rounds at 200, 400, ..., 1200
    assert model.n_imagined > 0
    scorer = model.env_model.dynamics.frame_scorer
    assert (scorer is not None and scorer[-1].weight.abs().sum() > 0) if "frame_prior" in variant else scorer is None  # CE reached it
    assert (model.env_model.dynamics.event_head is not None) == ("event_first" in variant)
    totals = model.diagnostics.validator_truth_totals
    assert totals["injected"] == model.n_imagined and 0 < totals["injected_correct"] <= totals["injected"]
    with open(f"{memory_logger.get_dir()}/progress.csv") as file:
        logged = file.readline().strip().split(",")
    assert "dyna/imagined_valid_fraction" in logged and "dyna/imagined_exact_fraction" not in logged
    # its pictures: the frames it draws beside the real ones, from the context the warm-up kept
    strip = imagine_beside_real(model, make_minatar_env("MinAtar/Breakout-v1", seed=3), horizon=5, warmup_steps=4)
    assert strip.imagined.shape == strip.real.shape and set(np.unique(strip.imagined)) <= {0, 1}
    # and its draws from one state beside the game's: seeded, and torch's own generator left as it was
    before = th.random.get_rng_state()
    drawn = [draw_outcomes(model, make_minatar_env("MinAtar/Breakout-v1", seed=3), draws=32, warmup_steps=4) for _ in range(2)]
    assert th.equal(th.random.get_rng_state(), before)
    assert [(o.frame.tobytes(), o.share) for o in drawn[0].model] == [(o.frame.tobytes(), o.share) for o in drawn[1].model]
    with pytest.raises(ValueError, match="context=EpisodeContext"):
        env = DynaDQN._wrap_env(make_minatar_env("MinAtar/Breakout-v1", seed=3), verbose=0, monitor_wrapper=False)
        rollout_beside_real(model, env, env.reset(), horizon=2)
    model.save(tmp_path / "sampled.zip")
    loaded = DynaDQN.load(tmp_path / "sampled.zip", env=make_minatar_env("MinAtar/Breakout-v1", seed=1))
    assert isinstance(loaded.env_model, SampledWorldModel)
    state = model.env_model.state_dict()
    assert loaded.env_model.state_dict().keys() == state.keys()
    assert all(th.equal(state[k], v) for k, v in loaded.env_model.state_dict().items())


def test_the_model_vouches_only_for_drawn_frames_whose_every_cell_is_sure_enough():
    """``min_cell_confidence``: a step is ``sure`` (which the validator's acceptance rule also asks for) when the
    frame of the outcome each row drew has its least sure cell, sigmoid(|logit|), at the setting; the value travels in
    the step's extras. Two outcomes set by hand: outcome 0 sure of every cell (0.993), outcome 1 doubting one channel
    (0.62); the prior draws them half and half, and each row's verdict is its own outcome's."""
    spec = FrameSpec(make_minatar_env("MinAtar/Breakout-v1").observation_space)
    model = SampledWorldModel(spec, 3, history=2, hidden=8, n_outcomes=2, min_cell_confidence=0.9)
    decoder, prior = model.dynamics.decoder[-1], model.dynamics.prior[-1]
    with th.no_grad():
        for layer in (decoder, prior):
            th.nn.init.zeros_(layer.weight)  # every cell of an outcome's channel at its bias, the prior at its bias
        decoder.bias.copy_(th.tensor([5.0, -5.0, 5.0, -5.0, -5.0, 5.0, 0.5, 5.0]))  # outcome 0's 4 channels, then 1's
        prior.bias.zero_()
    rows = 400
    state = ModelState(
        th.zeros(rows, 4, 10, 10, dtype=th.uint8),
        (th.zeros(rows, 1, 4, 10, 10, dtype=th.uint8), th.zeros(rows, dtype=th.long), th.zeros(rows, dtype=th.long)),
    )
    step = model.step(state, th.arange(rows) % 3)
    drew_first = step.frame[:, 0].amax((1, 2)) == 1  # outcome 0 lights channel 0, outcome 1 does not
    assert 0.4 < drew_first.float().mean() < 0.6
    expected = th.where(drew_first, th.sigmoid(th.tensor(5.0)), th.sigmoid(th.tensor(0.5)))
    assert step.extras is not None and th.allclose(step.extras["cell_confidence"], expected)
    assert th.equal(step.sure, drew_first)  # 0.993 >= 0.9 > 0.62, row by row
    model.min_cell_confidence = 0.995  # above every cell of both outcomes: nothing vouched for
    assert not model.step(state, th.arange(rows) % 3).sure.any()
    for bad in (1.0, 0.5):  # 1 accepts nothing; a cell is always at least 1/2 sure, so 0.5 would accept everything
        with pytest.raises(ValueError, match=rf"model_kwargs\['min_cell_confidence'\]={bad} must be 0 \(off\) or in \(0.5, 1\)"):
            DynaDQN(
                "MinAtarPolicy",
                make_minatar_env("MinAtar/Breakout-v1"),
                model_class=SampledWorldModel,
                model_kwargs={"min_cell_confidence": bad},
            )
    with pytest.raises(ValueError, match=r"min_cell_confidence.*state vectors have no cells"):
        SampledWorldModel(FrameSpec(spaces.Box(-1.0, 1.0, (4,), np.float32)), 2, min_cell_confidence=0.9)


def test_the_sampling_model_names_what_it_cannot_model():
    with pytest.raises(
        ValueError, match=r"models binary image frames \(MinAtar\) or state vectors without a frame stack, or grey image frames"
    ):
        SampledWorldModel(FrameSpec(spaces.Box(-1.0, 1.0, (8,), np.float32), n_stack=2), 2)  # stacked vectors
    with pytest.raises(ValueError, match=r"or grey image frames \(Atari\) with or without one; got binary frames"):
        SampledWorldModel(FrameSpec(spaces.Box(0, 1, (8, 10, 10), np.uint8), n_stack=2), 6)  # stacked binary frames
    with pytest.raises(
        ValueError, match=r"model_kwargs \['frame_prior'\] are not settings of .*PixelSampledDynamics \(for grey image frames\)"
    ):
        SampledWorldModel(FrameSpec(spaces.Box(0, 255, (4, 84, 84), np.uint8), n_stack=4), 6, frame_prior=8)  # binary frames' alone
    with pytest.raises(ValueError, match=r"model_kwargs\['history'\]=0"):
        DynaDQN("MinAtarPolicy", make_minatar_env("MinAtar/Breakout-v1"), model_class=SampledWorldModel, model_kwargs={"history": 0})
    with pytest.raises(ValueError, match=r"model_kwargs \['frame_prior'\] are not settings of .*VectorSampledDynamics .*accepted: history"):
        SampledWorldModel(FrameSpec(spaces.Box(-1.0, 1.0, (4,), np.float32)), 2, frame_prior=8)  # an image-only setting
    with pytest.raises(ValueError, match=r"model_kwargs\['frame_prior'\]=-1 must be an integer >= 0"):
        DynaDQN("MinAtarPolicy", make_minatar_env("MinAtar/Breakout-v1"), model_class=SampledWorldModel, model_kwargs={"frame_prior": -1})


def test_validity_of_vector_frames_is_equality_within_the_tolerance_and_classic_control_is_not_redrawn():
    """CartPole draws nothing after the reset: its judge does not redraw, and a predicted state counts as the
    emulator's within 0.01 + 0.05 |true| per entry (floats are never exactly equal), not beyond."""
    from stable_baselines3.common.env_util import make_vec_env

    env = make_vec_env("CartPole-v1", n_envs=1, seed=0)
    emulator = make_emulator(env)
    obs = env.reset()
    snapshots, starts = [], []
    for _ in range(20):
        snapshots.append(emulator.snapshot(0))
        starts.append(obs[0])
        obs, _, _, _ = env.step(np.array([1]))
    actions = np.ones(20, dtype=np.int64)
    real = emulator.step([emulator.restore(s) for s in snapshots], actions)
    spec = FrameSpec(env.observation_space)
    for offset, expected in ((1e-6, True), (0.5, False)):
        judge = ValidityJudge(emulator, spec, draws=64)
        assert not judge.redraws
        judge.start(th.as_tensor(np.stack(starts)), th.zeros(20, 0), snapshots)
        valid, _ = judge.judge(th.as_tensor(actions), as_step(real.frames + offset, real.rewards, real.terminated))
        assert bool(valid.all()) is expected and bool(valid.any()) is expected


class FixedPixels(Emulator):
    """A stand-in console that always shows one grey frame: ALE's kind of emulator, which cannot redraw."""

    def __init__(self, frame: np.ndarray) -> None:
        self.frame = frame

    def snapshot(self, env_index: int) -> bytes:
        return b""

    def restore(self, snapshot: bytes) -> None:
        return None

    def step(self, states, actions) -> EmulatorStep:
        n = len(states)
        return EmulatorStep(np.repeat(self.frame[None], n, 0), np.zeros(n, np.float32), np.zeros(n, bool))


def test_validity_of_pixel_frames_is_the_same_match_as_exactness():
    """On pixels validity is exactness as FrameSpec.frames_match has it: within the clipped loss's tolerance of the
    console's frame (a squared error of at most C = 15 per pixel on the 0..255 scale: 3.9 grey levels), so a 2-level difference is valid and a flipped pixel
    is not, whatever N of draws."""
    spec = FrameSpec(spaces.Box(0, 255, (1, 84, 84), np.uint8))
    frame = np.full((1, 84, 84), 100, np.uint8)
    near, flipped = frame + 2, frame.copy()
    flipped[0, 40, 40] = 255
    predicted = np.stack([near, flipped, frame])
    judge = ValidityJudge(FixedPixels(frame), spec, draws=64)
    judge.start(th.as_tensor(predicted), th.zeros(3, 0), [b""] * 3)
    valid, _ = judge.judge(th.zeros(3, dtype=th.long), as_step(predicted, np.zeros(3, np.float32), np.zeros(3, bool)))
    expected = spec.frames_match(th.as_tensor(predicted), th.as_tensor(np.stack([frame] * 3)))
    assert valid.tolist() == expected.tolist() == [True, False, True]
