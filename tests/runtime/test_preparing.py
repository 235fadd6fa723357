"""A node that prepares for seconds before its loop (a simulated camera building its field): health
says preparing with what and how far, never hung; the launcher prints it every second (issue 24)."""
import re
import textwrap

from rowpilot.testing import launch_graph

NODE = textwrap.dedent("""
    import time

    def main(node):
        with node.preparing("counting sheep") as progress:
            for i in range(40):          # 4 s, far past hang_timeout_s, outside any runtime call
                progress(i / 40)
                time.sleep(0.1)
        for _ in node.every(0.2):
            pass
""")

GRAPH = """
namespace: prep/1
clock: wall
bus: {multicast_scouting: false, shared_memory: false}
nodes:
  - name: shepherd
    run: shepherd
    hang_timeout_s: 1.0
"""


def test_a_preparing_node_says_what_and_how_far_every_second_and_is_never_hung(tmp_path):
    (tmp_path / "shepherd.py").write_text(NODE)
    # on the path of the launcher, which imports it to check the graph, and of the node
    with launch_graph(GRAPH, tmp_path, "--duration", "30", pythonpath=[tmp_path]) as g:
        out = g.wait_output("every node is up", timeout_s=60)
        g.stop()
    out = g.output()
    assert "--duration 30 s, counted from this launch" in out
    assert "shepherd: preparing: counting sheep" in out, out
    progress = [int(p) for p in re.findall(r"\[launch\s*\] shepherd: counting sheep, (\d+) %", out)]
    assert len(progress) >= 2 and progress == sorted(progress), out   # about one a second, rising
    assert "hung" not in out, out
    assert re.search(r"every node is up, \d+\.\d s after the launch", out), out
