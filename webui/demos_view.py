"""The demonstrations view: record, upload, watch, rank and delete demonstrations.

Ranking is by tiers: each demonstration gets a tier number (1 = best); demonstrations sharing a
number are tied. Rankings are always best first, so among negative demonstrations tier 1 is the
*least bad* failure. "Save ranking" sends the tiers to the server; the view always shows the
ranking the server holds, so a reload shows it as saved. Each listed demonstration plays in
place, to its last step; its uploader (or an admin) may delete it.
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Sequence
from concurrent.futures import Future

import numpy as np
import viser
from PIL import Image

from server.client import LeopardAPIError
from server.schemas import DemonstrationPublic, EnvPublic, Polarity
from trainer.envs.ref import env_of
from webui.demo_recorder import RecorderPanel
from webui.frames import clip_size, decode_jpeg
from webui.labelling import set_value
from webui.playback import Player, playback_fps
from webui.render_ahead import ClipRenderer
from webui.render_cache import ClipKey
from webui.session import Session
from webui.viser_compat import LiteralColor, show_jpeg

MAX_PLAY_STEPS = 1000  # a whole demonstration of every paper env (horizons 250 and 1000)
THUMBNAIL_WIDTH = 240
UNRANKED = "unranked"
POLARITIES: tuple[Polarity, ...] = ("positive", "negative")
UPLOAD_COLOURS: dict[Polarity, LiteralColor] = {"positive": "green", "negative": "red"}
ENV_POLL_SECONDS = 5.0


def tiers_from_choices(choices: dict[int, str]) -> list[list[int]]:
    """Tiers best first from each demonstration's chosen tier label (``"1"``, ``"2"``, …).

    Unranked demonstrations are left out; tier numbers with no demonstration are skipped.

    Args:
        choices: demonstration id -> tier label or ``UNRANKED``.
    """
    by_tier: dict[int, list[int]] = {}
    for demo_id, label in choices.items():
        if label != UNRANKED:
            by_tier.setdefault(int(label), []).append(demo_id)
    return [sorted(by_tier[tier]) for tier in sorted(by_tier)]


def choices_from_tiers(tiers: Sequence[Sequence[int]], demo_ids: Sequence[int]) -> dict[int, str]:
    """The inverse of `tiers_from_choices` for the demonstrations listed now."""
    tier_of = {demo_id: str(index + 1) for index, tier in enumerate(tiers) for demo_id in tier}
    return {demo_id: tier_of.get(demo_id, UNRANKED) for demo_id in demo_ids}


class DemonstrationsView:
    """The widgets of the demonstrations tab for one browser.

    Args:
        client: the browser.
        session: its signed-in session.
        renderer: the process-wide clip renderer (for thumbnails and playback).
        clip_height: pixel height of the preview.
    """

    def __init__(
        self,
        client: viser.ClientHandle,
        session: Session,
        renderer: ClipRenderer,
        *,
        clip_height: int = 240,
    ) -> None:
        self.client = client
        self.session = session
        self.renderer = renderer
        self.clip_height = clip_height
        self.envs: dict[str, EnvPublic] = {}
        self._lists: list[viser.GuiFolderHandle] = []
        self._tier_inputs: dict[Polarity, dict[int, viser.GuiDropdownHandle[str]]] = {}
        self._preview_frames: list[bytes] = []
        self._lock = threading.RLock()  # a cached thumbnail's callback runs inside reload
        self._stop = threading.Event()
        self._playing: viser.GuiImageHandle | None = None
        self._list_images: list[viser.GuiImageHandle] = []  # the images of the list shown now
        gui = client.gui
        gui.add_markdown(
            "**Demonstrations** show the agent what to do (*positive*) and what not to do "
            "(*negative*). Record one by playing below, or upload a `.npz` file with "
            "`observations` and `actions` (and the env's `render_*` arrays to see it played back)."
        )
        self.gui_env = gui.add_dropdown("Environment", options=["(none yet)"])
        self.recorder = RecorderPanel(client, session, lambda: self.env, self._on_recorded)
        self.gui_note = gui.add_text(
            "Note", initial_value="", hint="optional: what this demo shows (its name in the list)"
        )
        self.gui_upload = {
            polarity: gui.add_upload_button(
                f"Upload {polarity} demo (.npz)",
                color=UPLOAD_COLOURS[polarity],
                icon=viser.Icon.UPLOAD,
            )
            for polarity in POLARITIES
        }
        self.gui_upload_status = gui.add_markdown("")
        self.player = Player(show=self._show_preview_frame)
        self.gui_lists = gui.add_folder("Demonstrations of this environment")
        self._bind()

    def _bind(self) -> None:
        self.gui_env.on_update(self._on_env)
        for polarity, button in self.gui_upload.items():
            button.on_upload(functools.partial(self._on_upload, polarity))

    def _on_env(self, _event: object) -> None:
        self.recorder.describe_env(self.env)
        self.reload()

    def _on_recorded(self, message: str) -> None:
        self.reload()
        self.gui_upload_status.content = message

    def _on_upload(
        self, polarity: Polarity, event: viser.GuiEvent[viser.GuiUploadButtonHandle]
    ) -> None:
        self.upload(polarity, event.target.value.content)

    @property
    def env(self) -> EnvPublic | None:
        return self.envs.get(self.gui_env.value)

    def start(self) -> None:
        self.player.start()
        threading.Thread(target=self._watch_envs, name="leopard-envs", daemon=True).start()

    def stop(self) -> None:
        self.player.stop()
        self.recorder.stop()
        self._stop.set()

    def _watch_envs(self) -> None:
        while not self._stop.is_set():
            self.refresh_envs()
            self._stop.wait(ENV_POLL_SECONDS)

    def refresh_envs(self) -> None:
        """Fetch the server's environments; when they changed, update the dropdown and list."""
        api = self.session.api
        assert api is not None
        try:
            envs = {env.name: env for env in api.list_envs()}
        except Exception as error:
            self.session.report(error)
            return
        if not envs or tuple(envs) == tuple(self.envs):
            return
        self.envs = envs
        # Keeps the selection if it is still there, else selects the first (which reloads).
        self.gui_env.options = list(envs)

    def upload(self, polarity: Polarity, content: bytes) -> None:
        """Send a file to the server and say, in words, what it made of it."""
        api, env = self.session.api, self.env
        if api is None or env is None:
            self.gui_upload_status.content = "**Not stored:** no environment is registered yet."
            return
        try:
            demo = api.upload_demonstration(env.name, polarity, content, note=self.gui_note.value)
        except LeopardAPIError as error:
            self.gui_upload_status.content = f"**Not stored.** The server said: {error.detail}"
            return
        except Exception as error:
            self.session.report(error)
            return
        set_value(self.gui_note, "")  # the next upload gets its own note
        self.reload()  # first, so the message appears with the new list
        self.gui_upload_status.content = f"**Stored** {polarity} demonstration **#{demo.id}**."

    def reload(self) -> None:
        """Rebuild both lists from the server (demonstrations, rankings, thumbnails)."""
        api, env = self.session.api, self.env
        if api is None or env is None:
            return
        try:
            demos = {p: api.list_demonstrations(env.name, p) for p in POLARITIES}
            rankings = {p: api.get_ranking(env.name, p) for p in POLARITIES}
        except Exception as error:
            self.session.report(error)
            return
        with self._lock, self.client.atomic(), self.gui_lists:
            self._playing = None  # its image goes with the old list
            self._list_images = []
            for folder in self._lists:
                folder.remove()
            self._lists = []
            for polarity in POLARITIES:
                ranking = rankings[polarity]
                tiers = ranking.tiers if ranking is not None else []
                self._build_list(env, polarity, demos[polarity], tiers)

    def _build_list(
        self,
        env: EnvPublic,
        polarity: Polarity,
        demos: list[DemonstrationPublic],
        tiers: list[list[int]],
    ) -> None:
        gui = self.client.gui
        folder = gui.add_folder(f"{polarity.capitalize()} demonstrations ({len(demos)})")
        self._lists.append(folder)
        choices = choices_from_tiers(tiers, [demo.id for demo in demos])
        options = [UNRANKED, *(str(tier) for tier in range(1, len(demos) + 1))]
        inputs: dict[int, viser.GuiDropdownHandle[str]] = {}
        with folder:
            if not demos:
                gui.add_markdown(f"*No {polarity} demonstrations yet.*")
            for demo in demos:
                gui.add_markdown(demo_line(demo))
                image = gui.add_image(
                    np.full((THUMBNAIL_WIDTH // 2, THUMBNAIL_WIDTH, 3), 235, dtype=np.uint8),
                    format="jpeg",
                )
                self._list_images.append(image)
                self._request_thumbnail(env, demo, image)
                play = gui.add_button(f"Play #{demo.id}", icon=viser.Icon.PLAYER_PLAY)
                play.on_click(functools.partial(self._on_play, env, demo, image))
                if self._may_delete(demo):
                    delete = gui.add_button(
                        f"Delete #{demo.id}", color="red", icon=viser.Icon.TRASH
                    )
                    delete.on_click(functools.partial(self._on_delete, demo))
                inputs[demo.id] = gui.add_dropdown(
                    f"Tier of #{demo.id}", options=options, initial_value=choices[demo.id]
                )
            if demos:
                gui.add_markdown(TIER_HELP[polarity])
                save = gui.add_button(f"Save {polarity} ranking", icon=viser.Icon.DEVICE_FLOPPY)
                save.on_click(functools.partial(self._on_save, polarity))
                status = "saved" if tiers else "not ranked yet"
                gui.add_markdown(f"Ranking on the server: {_describe_tiers(tiers) or status}")
        self._tier_inputs[polarity] = inputs

    def _may_delete(self, demo: DemonstrationPublic) -> bool:
        return demo.uploader == self.session.labeller or self.session.role == "admin"

    def _on_delete(self, demo: DemonstrationPublic, _event: object) -> None:
        self.delete(demo)

    def delete(self, demo: DemonstrationPublic) -> None:
        api = self.session.api
        if api is None:
            return
        try:
            api.delete_demonstration(demo.id)
        except LeopardAPIError as error:
            self.gui_upload_status.content = f"**Not deleted.** {error.detail}"
            return
        except Exception as error:
            self.session.report(error)
            return
        self.reload()
        self.gui_upload_status.content = f"**Deleted** {demo.polarity} demonstration #{demo.id}."

    def _on_play(
        self,
        env: EnvPublic,
        demo: DemonstrationPublic,
        image: viser.GuiImageHandle,
        _event: object,
    ) -> None:
        self.play(env, demo, image)

    def _on_save(self, polarity: Polarity, _event: object) -> None:
        self.save_ranking(polarity)

    def save_ranking(self, polarity: Polarity) -> None:
        api, env = self.session.api, self.env
        if api is None or env is None:
            return
        choices = {demo_id: box.value for demo_id, box in self._tier_inputs[polarity].items()}
        try:
            api.put_ranking(env.name, polarity, tiers_from_choices(choices))
        except LeopardAPIError as error:
            self.gui_upload_status.content = f"**Ranking not saved.** {error.detail}"
            return
        except Exception as error:
            self.session.report(error)
            return
        self.reload()
        self.gui_upload_status.content = f"**Saved** the {polarity} ranking."

    def _clip_key(self, env: EnvPublic, demo: DemonstrationPublic, length: int) -> ClipKey:
        width, height = clip_size(env.gym_id, height=self.clip_height)
        return ClipKey(env.name, "demonstration", str(demo.id), 0, length, width, height)

    def _submit(
        self, env: EnvPublic, demo: DemonstrationPublic, *, length: int
    ) -> Future[list[bytes]]:
        api = self.session.api
        assert api is not None
        key = self._clip_key(env, demo, max(min(length, demo.length), 1))
        return self.renderer.submit(key, env_of(env), lambda: api.get_demonstration_arrays(demo.id))

    def _request_thumbnail(
        self, env: EnvPublic, demo: DemonstrationPublic, image: viser.GuiImageHandle
    ) -> None:
        def show(future: Future[list[bytes]]) -> None:
            if future.exception() is not None:
                return
            with self._lock:  # the list may have been rebuilt meanwhile: its image is gone
                if image in self._list_images:
                    image.image = thumbnail(decode_jpeg(future.result()[0]))

        self._submit(env, demo, length=1).add_done_callback(show)

    def play(self, env: EnvPublic, demo: DemonstrationPublic, image: viser.GuiImageHandle) -> None:
        """Play a demonstration in its own place in the list, every step, looping."""
        try:
            frames = self._submit(env, demo, length=MAX_PLAY_STEPS).result()
        except Exception as error:
            self.gui_upload_status.content = f"**Cannot play #{demo.id}:** {error}"
            return
        with self._lock, self.client.atomic():
            if image not in self._list_images:
                return  # the list changed while it rendered
            self._stop_playing()
            self._preview_frames = frames
            self._playing = image
            self.player.load(len(frames), playback_fps(env.gym_id))
            self._show_preview_frame(0)

    def _stop_playing(self) -> None:
        self._playing = None

    def _show_preview_frame(self, frame: int) -> None:
        image = self._playing
        if image is not None and frame < len(self._preview_frames):
            show_jpeg(image, self._preview_frames[frame])


def thumbnail(frame: np.ndarray, *, width: int = THUMBNAIL_WIDTH) -> np.ndarray:
    """``frame`` (uint8 ``[H, W, 3]``) scaled to ``width`` pixels wide, keeping its aspect."""
    height = max(round(frame.shape[0] * width / frame.shape[1]), 1)
    return np.asarray(Image.fromarray(frame).resize((width, height), Image.Resampling.BILINEAR))


TIER_HELP: dict[Polarity, str] = {
    "positive": "Tier 1 is the **best**; give equally good demonstrations the same tier.",
    "negative": (
        "Tier 1 is the **least bad** failure (rankings are always best first); give equally "
        "bad demonstrations the same tier."
    ),
}


def demo_line(demo: DemonstrationPublic) -> str:
    """Name, length, the env's return where known, and uploader of a demonstration."""
    title = f"**{demo.note}** · #{demo.id}" if demo.note else f"**Demonstration #{demo.id}**"
    parts = [title, f"{demo.length} steps"]
    if demo.true_return is not None:
        parts.append(f"env return **{demo.true_return:.1f}**")
    parts.append(f"by {demo.uploader}")
    return " · ".join(parts)


def _describe_tiers(tiers: Sequence[Sequence[int]]) -> str:
    return " > ".join(" = ".join(f"#{i}" for i in tier) for tier in tiers)
