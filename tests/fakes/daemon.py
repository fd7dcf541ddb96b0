"""Stand-ins for the daemon where only the part talking to it is under test.

:class:`DaemonStandIn` binds the daemon's two endpoints on real loopback sockets;
:class:`NullPipeline` and :class:`NoFit` take a device's samples or a bridge's frames and do
nothing with them.
"""

from __future__ import annotations

import threading

import zmq

from vhand_live.model.pose import HandPose
from vhand_live.wire import HAND_POSE_TOPICS, Observation, decode_observation, encode_pose


class DaemonStandIn:
    """Answers observation ``seq`` with ``poses[seq]`` on its pose stream (same stamp).

    With ``other_hand`` it runs a second hand too, as a daemon with a glove on the other hand
    does: before each answer it publishes a pose of the other hand with a newer stamp. With
    ``match_hand`` it answers each observation with the pose of its ``hand`` instead. With
    ``reverse_pairs`` it answers two observations of one stamp (both hands of a frame) in the
    reverse order, the second one's first, as a daemon whose other hand's fit ends first does.
    """

    def __init__(
        self,
        poses: list[HandPose],
        other_hand: bool = False,
        match_hand: bool = False,
        reverse_pairs: bool = False,
    ) -> None:
        self.other_hand = other_hand
        self.match_hand = match_hand  # answer with the pose of the observation's hand
        self.reverse_pairs = reverse_pairs
        self.ctx: zmq.Context = zmq.Context()
        self.sub = self.ctx.socket(zmq.SUB)
        self.pub = self.ctx.socket(zmq.PUB)
        for s in (self.sub, self.pub):
            s.setsockopt(zmq.LINGER, 0)
        self.observe = f"tcp://127.0.0.1:{self.sub.bind_to_random_port('tcp://127.0.0.1')}"
        self.poses_endpoint = f"tcp://127.0.0.1:{self.pub.bind_to_random_port('tcp://127.0.0.1')}"
        self.sub.setsockopt(zmq.SUBSCRIBE, b"observation")
        self.poses = poses
        self.observations: list = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop)
        self._thread.start()

    def _loop(self) -> None:
        # reverse_pairs: the first observation of a frame, not answered yet
        waiting: Observation | None = None
        while not self._stop.is_set():
            if not self.sub.poll(20):
                continue
            obs = decode_observation(self.sub.recv_multipart())
            self.observations.append(obs)
            if not self.reverse_pairs:
                self._answer(obs)
            elif waiting is None:
                waiting = obs
            else:
                second_first = waiting.stamp == obs.stamp
                for answered in (obs, waiting) if second_first else (waiting, obs):
                    self._answer(answered)
                waiting = None

    def _answer(self, obs: Observation) -> None:
        pose = self.poses[obs.seq % len(self.poses)]
        if self.match_hand:
            pose = next(p for p in self.poses if p.hand == obs.hand)
        if self.other_hand:
            other = "left" if pose.hand == "right" else "right"
            glove = HandPose.from_angles({"index_pip_flex": 80.0}, hand=other)
            payload = encode_pose(glove, seq=obs.seq, stamp=obs.stamp + 1.0, source="g")[1]
            self.pub.send_multipart([HAND_POSE_TOPICS[other], payload])
        payload = encode_pose(pose, seq=obs.seq, stamp=obs.stamp, source="t")[1]
        self.pub.send_multipart([HAND_POSE_TOPICS[pose.hand], payload])

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.sub.close(0)
        self.pub.close(0)
        self.ctx.term()


class NullPipeline:
    """Stands in for the pipeline where only the device is under test."""

    def submit_angles(self, *args: object, **kwargs: object) -> bool:
        return True

    def submit_channels(self, *args: object, **kwargs: object) -> bool:
        return True


class NoFit:
    """Stops the loop after detection (the 2D part does not need a fit)."""

    def exchange(self, frames: list[bytes], stamp: float) -> None:
        return None
