"""The node tests cannot hear other runs (issue 20, point 5): what the test set-up relies on,
checked on this rclpy / rmw_fastrtps.

- With automatic discovery OFF (common.IN_PROCESS_DISCOVERY, the in-process node tests),
  the nodes of one Context still see each other and talk (topics and services), while a
  process on the same domain with LOCALHOST discovery, which another Context does see,
  neither sees them nor is seen: its latched obstacles and its ``plan_tour`` server stay out.
- Domains are handed out without collisions: another test process never gets one this
  process holds, and a domain some process is on already is seen as taken.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator

import pytest
from common import PROCESS_DISCOVERY, REPO, domains_in_use, init_context, process_env, ros_domain
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile
from std_msgs.msg import String

from pathcoord_interfaces.srv import PlanTour

DOMAIN = ros_domain(0)
#: Seconds within which a LOCALHOST Context discovers the intruder (the control); the
#: OFF Context is given the same time to (wrongly) see it.
DISCOVERY_TIMEOUT = 30.0

#: Another process on the same domain, as another test run or a robot stack would be: a
#: latched publisher on ``obstacles`` and a ``plan_tour`` server (that answers BUSY).
INTRUDER = textwrap.dedent("""
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from std_msgs.msg import String
    from pathcoord_interfaces.srv import PlanTour
    rclpy.init()
    node = rclpy.create_node("intruder")
    pub = node.create_publisher(String, "obstacles", QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    pub.publish(String(data="foreign"))
    def busy(req, resp):
        resp.error_code = PlanTour.Response.BUSY
        return resp
    node.create_service(PlanTour, "plan_tour", busy)
    print("up", flush=True)
    rclpy.spin(node)  # until terminated
""")


@pytest.fixture
def intruder() -> Iterator[subprocess.Popen]:
    proc = subprocess.Popen([sys.executable, "-c", INTRUDER], env=process_env(DOMAIN), cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "up", proc.stdout.read()
        yield proc
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def spin_until(executor: SingleThreadedExecutor, cond, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            return False
        executor.spin_once(timeout_sec=0.02)
    return True


def test_nodes_of_one_context_talk_without_discovery():
    ctx = init_context(DOMAIN)  # OFF
    try:
        from rclpy.node import Node

        a, b = Node("iso_a", context=ctx), Node("iso_b", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(a)
        ex.add_node(b)
        got: list[str] = []
        b.create_subscription(String, "chatter", lambda m: got.append(m.data), 10)
        pub = a.create_publisher(String, "chatter", 10)
        srv = b.create_service(PlanTour, "plan_tour", lambda req, resp: resp)
        cli = a.create_client(PlanTour, "plan_tour")
        assert spin_until(ex, lambda: pub.get_subscription_count() == 1 and cli.service_is_ready(), 20.0)
        pub.publish(String(data="hello"))
        assert spin_until(ex, lambda: got == ["hello"], 20.0)
        fut = cli.call_async(PlanTour.Request())
        assert spin_until(ex, fut.done, 20.0) and fut.result().error_code == PlanTour.Response.NONE
        srv.destroy()
        ex.shutdown()
    finally:
        ctx.try_shutdown()


def test_a_process_on_the_same_domain_is_neither_seen_nor_sees(intruder):
    off = init_context(DOMAIN)
    control = init_context(DOMAIN, PROCESS_DISCOVERY)
    try:
        from rclpy.node import Node

        mine, ctl = Node("isolated", context=off), Node("control", context=control)
        ex_off, ex_ctl = SingleThreadedExecutor(context=off), SingleThreadedExecutor(context=control)
        ex_off.add_node(mine)
        ex_ctl.add_node(ctl)
        got: list[str] = []
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        mine.create_subscription(String, "obstacles", lambda m: got.append(m.data), latched)
        mine_cli = mine.create_client(PlanTour, "plan_tour")
        ctl_cli = ctl.create_client(PlanTour, "plan_tour")
        # The control: with LOCALHOST discovery another Context finds the intruder's server.
        assert spin_until(ex_ctl, ctl_cli.service_is_ready, DISCOVERY_TIMEOUT), "the control never saw the intruder"
        assert spin_until(ex_ctl, lambda: "intruder" in ctl.get_node_names(), DISCOVERY_TIMEOUT)
        # The OFF Context, given as long, sees nothing of it, and is not seen by it.
        t_end = time.monotonic() + 3.0
        while time.monotonic() < t_end:
            ex_off.spin_once(timeout_sec=0.02)
        assert not mine_cli.service_is_ready() and got == []
        assert "intruder" not in mine.get_node_names()
        assert mine.count_publishers("obstacles") == 0
        # The control sees the domain as the intruder does (LOCALHOST): no trace of the OFF node.
        ctl.create_publisher(String, "obstacles", 10)
        assert spin_until(ex_ctl, lambda: ctl.count_publishers("obstacles") == 2, DISCOVERY_TIMEOUT)
        assert "isolated" not in ctl.get_node_names() and ctl.count_subscribers("obstacles") == 0
        ex_off.shutdown()
        ex_ctl.shutdown()
    finally:
        off.try_shutdown()
        control.try_shutdown()


def test_a_domain_some_process_is_on_is_seen_as_taken(intruder):
    assert DOMAIN in domains_in_use()


def test_another_test_process_gets_other_domains():
    mine = {ros_domain(k) for k in range(5)}
    assert len(mine) == 5 and all(1 <= d <= 100 for d in mine)
    code = "import common; print(*[common.ros_domain(k) for k in range(5)])"
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO / "test", capture_output=True, text=True,
                         timeout=60, check=True).stdout
    theirs = {int(d) for d in out.split()}
    assert len(theirs) == 5 and not theirs & mine
