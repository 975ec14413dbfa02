"""The hardware thread's back-off: fresh faults start it over, a flapping controller does not."""

from appliance.service.reopen import FIRST_RETRY_S, LONGEST_RETRY_S, STEADY_AFTER_OPEN_S, ReopenSchedule


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def waits(schedule: ReopenSchedule, clock: Clock) -> float:
    """Seconds until the schedule lets the devices open."""
    start = clock.now
    while not schedule.due():
        clock.now += 0.25
    return clock.now - start


def test_an_unplugged_controller_is_tried_at_1_2_4_then_every_10_s_and_logged_once():
    clock = Clock()
    schedule = ReopenSchedule(clock)
    assert schedule.due()  # at start
    repeats = [schedule.failed("controller_unavailable", while_open=False) for _ in range(6)]
    assert repeats == [False, True, True, True, True, True]
    clock.now = 1000.0
    schedule = ReopenSchedule(clock)
    gaps = []
    for _ in range(6):
        schedule.failed("controller_unavailable", while_open=False)
        gaps.append(waits(schedule, clock))
    assert gaps == [1.0, 2.0, 4.0, 8.0, LONGEST_RETRY_S, LONGEST_RETRY_S]


def test_a_fault_after_a_steady_spell_is_news_and_reopens_at_once():
    clock = Clock()
    schedule = ReopenSchedule(clock)
    for _ in range(5):  # missing at boot: the back-off reached 10 s
        schedule.failed("controller_unavailable", while_open=False)
    clock.now += 60
    assert not schedule.opened()  # the recovery from a told fault is news
    clock.now += STEADY_AFTER_OPEN_S
    assert schedule.failed("controller_unavailable", while_open=True) is False  # logged at ERROR
    assert waits(schedule, clock) == 0.0
    assert not schedule.opened()  # told at INFO
    clock.now += 0.5
    schedule.failed("controller_unavailable", while_open=True)
    assert waits(schedule, clock) == FIRST_RETRY_S


def test_a_controller_that_drops_soon_after_each_open_backs_off():
    clock = Clock()
    schedule = ReopenSchedule(clock)
    schedule.opened()
    told, gaps = [], []
    for _ in range(5):
        clock.now += 1.0
        told.append(not schedule.failed("controller_unavailable", while_open=True))
        gaps.append(waits(schedule, clock))
        schedule.opened()
    assert told == [True, False, False, False, False]
    assert gaps == [1.0, 2.0, 4.0, 8.0, LONGEST_RETRY_S]
    assert schedule.opened() is True  # recovered again, from a drop that repeated: not told


def test_another_kind_of_fault_is_news_even_while_backing_off():
    clock = Clock()
    schedule = ReopenSchedule(clock)
    schedule.failed("controller_unavailable", while_open=False)
    assert schedule.failed("camera_unavailable", while_open=False) is False
