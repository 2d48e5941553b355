"""A synthetic RGB-D camera on the robot: simulated humans as photo billboards a real detector finds.

:meth:`SyntheticCamera.render` draws, for a robot pose and the humans' positions and radii
(navigation frame), what an aligned RGB-D camera would give:

- **colour** (H, W, 3) uint8 RGB: a static floor and wall, then each human as a billboard of a
  real person photo (:class:`PersonSprite`; by default four appearances, :func:`default_sprites`:
  the cameraman of scikit-image's ``camera.png``, head to thighs, with its own background, and
  the astronaut of ``astronaut.png``, head to waist, cut out, each also mirrored; plus two
  trouser legs) facing the camera, scaled by distance (1.75 m tall), its coat recoloured per
  human so that appearance models can tell people apart;
- **depth** (H, W) uint16 millimetres (``16UC1``, 0 = no return): the floor, and each human's
  billboard (photo and legs) as the front of an upright cylinder of the human's radius, flat at
  the body axis's depth where the photo is wider than the body. Colour and depth agree pixel by
  pixel, as in an aligned RGB-D image.

Nearer humans hide farther ones (a z-buffer), humans behind the camera or nearer than
``near`` are skipped, and humans partly outside the image are clipped, as in a real camera.
Only numpy and OpenCV are used while rendering; scikit-image is needed once, to load the
default sprite.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from perception.camera import CameraIntrinsics, CameraMount, PlanarPose, d435_intrinsics

HUMAN_HEIGHT = 1.75
"""Height (m) of a rendered human, feet to the top of the head."""

# Coat colours (RGB) given to humans in index order, cycling.
PALETTE = np.array([(200, 40, 40), (40, 90, 200), (40, 160, 60), (210, 170, 30), (140, 50, 170),
                    (30, 170, 170), (220, 110, 30), (120, 120, 120), (200, 60, 140), (90, 60, 30)], np.uint8)


@dataclass
class PersonSprite:
    """A cut-out person photo and where it sits on a human's body."""

    gray: np.ndarray
    """(h, w) uint8 grey photo."""
    mask: np.ndarray
    """(h, w) bool, True on the person (the rest is the photo's own background)."""
    coat: np.ndarray
    """(h, w) bool, the dark clothes that are recoloured per human."""
    bottom: float
    """Height (m) on the body of the photo's bottom row (its top row is the head top)."""
    legs: float
    """Column of the legs below the photo, as a fraction of the photo's width."""

    @classmethod
    def cameraman(cls) -> PersonSprite:
        """The cameraman of scikit-image's ``camera.png`` (head to thighs, 1.75 m to 0.55 m)."""
        try:
            from skimage.data import camera
        except ImportError as exc:  # optional: only the default sprite needs it
            raise ImportError("the default person sprite needs scikit-image (pip install scikit-image)") from exc
        crop = camera()[55:512, 0:330]
        # The coat and hair are the darkest large region; closing joins them across the face.
        dark = (cv2.GaussianBlur(crop, (5, 5), 0) < 60).astype(np.uint8)
        mask = cv2.morphologyEx(dark, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (31, 31)))
        _, labels, stats, _ = cv2.connectedComponentsWithStats(mask)
        mask = (labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))).astype(np.uint8)
        # Fill holes: background is whatever a flood fill from the (padded) border reaches.
        outside = np.pad(mask, 1)
        cv2.floodFill(outside, np.zeros((outside.shape[0] + 2, outside.shape[1] + 2), np.uint8), (0, 0), 2)
        mask = outside[1:-1, 1:-1] != 2
        rows = np.flatnonzero(mask.any(axis=1))
        cols = np.flatnonzero(mask.any(axis=0))
        box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
        gray, mask = crop[box], mask[box]
        coat = mask & (gray < 70)
        coat[: int(0.25 * gray.shape[0]), int(0.45 * gray.shape[1]):] = False  # the hair keeps its colour
        bottom_rows = np.nonzero(mask[-10:])[1]
        return cls(gray=gray, mask=mask, coat=coat, bottom=0.55, legs=float(bottom_rows.mean() + 0.5) / gray.shape[1])

    @classmethod
    def astronaut(cls) -> PersonSprite:
        """Eileen Collins in scikit-image's ``astronaut.png`` (head to waist, drawn from 1.75 m down to 0.55 m like the cameraman: YOLO found it far less often drawn to scale, 0.85 m),
        cut out of its background with OpenCV's GrabCut; the orange suit is the recoloured coat."""
        try:
            from skimage.data import astronaut
        except ImportError as exc:
            raise ImportError("the default person sprites need scikit-image (pip install scikit-image)") from exc
        rgb = astronaut()
        labels = np.zeros(rgb.shape[:2], np.uint8)
        models = (np.zeros((1, 65)), np.zeros((1, 65)))
        cv2.setRNGSeed(0)
        cv2.grabCut(np.ascontiguousarray(rgb[..., ::-1]), labels, (60, 20, 340, 492), *models, 5, cv2.GC_INIT_WITH_RECT)
        mask = (labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)
        mask[:, 380:] = False  # the flag pole and the helmet's far side
        rows = np.flatnonzero(mask.any(axis=1))
        cols = np.flatnonzero(mask.any(axis=0))
        box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
        rgb, mask = rgb[box], mask[box]
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        r, g, b = (rgb[..., c].astype(np.int32) for c in range(3))
        coat = mask & (r > 120) & (r - b > 70) & (g < r - 30)
        bottom_rows = np.nonzero(mask[-10:])[1]
        return cls(gray=gray, mask=mask, coat=coat, bottom=0.55, legs=float(bottom_rows.mean() + 0.5) / gray.shape[1])

    def mirrored(self) -> PersonSprite:
        """The same person seen from the other side (flipped left-right)."""
        return PersonSprite(gray=self.gray[:, ::-1].copy(), mask=self.mask[:, ::-1].copy(),
                            coat=self.coat[:, ::-1].copy(), bottom=self.bottom, legs=1.0 - self.legs)


def default_sprites() -> list[PersonSprite]:
    """The synthetic camera's people: two photos, each also mirrored (four appearances)."""
    cameraman, astronaut = PersonSprite.cameraman(), PersonSprite.astronaut()
    return [cameraman, cameraman.mirrored(), astronaut, astronaut.mirrored()]


def _as_pose(pose) -> PlanarPose:
    return pose if isinstance(pose, PlanarPose) else PlanarPose(*(float(v) for v in pose))


@dataclass(frozen=True)
class HumanView:
    """Where one human lands in the image."""

    index: int
    """Row of the human in the inputs."""
    tlwh: np.ndarray
    """(4,) the human's full extent in the image (px), clipped to the image."""
    depth: float
    """Distance (m) along the optical axis to the human's axis."""


class SyntheticCamera:
    """Renders the humans seen by a camera on the robot (see the module docstring).

    Parameters
    ----------
    intrinsics : of the colour and aligned depth images; default: D435 640x480, 69.4 deg HFOV.
    mount : camera_link in the base frame; the default is 1 m up, looking forward, level.
    sprite : a single person photo for everyone; default: :func:`default_sprites`, given to the
        humans by index (cycling), so that appearance models see several people.
    near, far : humans whose axis is nearer (m) are not drawn; depths beyond ``far`` are 0.
    colors : (K, 3) uint8 coat colours by human index (cycling); default :data:`PALETTE`.
    seed : of the static background texture.
    """

    def __init__(self, intrinsics: CameraIntrinsics | None = None, mount: CameraMount | None = None,
                 sprite: PersonSprite | None = None, near: float = 0.4, far: float = 10.0,
                 colors: np.ndarray | None = None, seed: int = 0):
        self.intrinsics = intrinsics if intrinsics is not None else d435_intrinsics()
        self.mount = mount if mount is not None else CameraMount()
        self.sprites = [sprite] if sprite is not None else default_sprites()
        self.sprite = self.sprites[0]
        self.near, self.far = float(near), float(far)
        self.colors = np.asarray(colors if colors is not None else PALETTE, np.uint8).reshape(-1, 3)
        self._background, self._floor_depth = self._static_scene(np.random.default_rng(seed))

    # -- background ---------------------------------------------------------------------------------
    def _pixel_rays_base(self) -> np.ndarray:
        """(H, W, 3) base-frame direction of each pixel centre's ray."""
        k = self.intrinsics
        u, v = np.meshgrid(np.arange(k.width) + 0.5, np.arange(k.height) + 0.5)
        optical = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], axis=-1)
        return optical @ self.mount.rotation.T

    def _static_scene(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """The colour and depth the camera sees without humans: a floor (z = 0) and a bright wall."""
        k = self.intrinsics
        rays = self._pixel_rays_base()
        height = self.mount.xyz[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(rays[..., 2] < -1e-6, -height / rays[..., 2], np.inf)
        optical_z = t  # optical rays have unit z, so the ray parameter is the depth
        floor = np.isfinite(optical_z) & (optical_z <= self.far)
        image = np.empty((k.height, k.width, 3), np.uint8)
        wall = rng.normal(0.0, 6.0, (k.height, k.width, 1))
        image[:] = np.clip(np.array([185.0, 190.0, 200.0]) + wall, 0, 255).astype(np.uint8)
        tiles = rng.normal(0.0, 12.0, (k.height, k.width, 1))
        image[floor] = np.clip(np.array([120.0, 112.0, 100.0]) + tiles[floor], 0, 255).astype(np.uint8)
        depth = np.where(floor, optical_z, np.inf).astype(np.float32)
        return image, depth

    # -- humans ---------------------------------------------------------------------------------------
    def views(self, robot_pose: PlanarPose | tuple[float, float, float], human_pos: np.ndarray) -> list[HumanView]:
        """Where the humans (arguments as for :meth:`render`) land in the image, farthest first."""
        robot_pose = _as_pose(robot_pose)
        positions = np.asarray(human_pos, dtype=np.float64).reshape(-1, 2)
        views = []
        for i, position in enumerate(positions):
            placement = self._placement(robot_pose, position, i)
            if placement is not None:
                views.append(HumanView(i, placement[0], placement[1]))
        return sorted(views, key=lambda view: -view.depth)

    def _geometry(self, robot_pose: PlanarPose, position: np.ndarray):
        """(u of the body axis, v of the head top, v of the feet, depth of the axis) or None if too near."""
        base_xy = robot_pose.world_to_base(position)[0]
        top, bottom = self.mount.base_to_optical(np.array([[*base_xy, HUMAN_HEIGHT], [*base_xy, 0.0]]))
        depth = float(0.5 * (top[2] + bottom[2]))
        if min(top[2], bottom[2]) < self.near:
            return None
        (u_top, v_top), (_, v_bottom) = self.intrinsics.project(np.array([top, bottom]))
        return float(u_top), float(v_top), float(v_bottom), depth

    def sprite_of(self, index: int) -> PersonSprite:
        """The appearance of human ``index``."""
        return self.sprites[index % len(self.sprites)]

    def _extent(self, u: float, v_top: float, v_bottom: float, sprite: PersonSprite) -> np.ndarray:
        """(4,) unclipped tlwh of the body: the photo's width, head top to feet."""
        photo_height = (HUMAN_HEIGHT - sprite.bottom) / HUMAN_HEIGHT * (v_bottom - v_top)
        width = photo_height * sprite.gray.shape[1] / sprite.gray.shape[0]
        return np.array([u - 0.5 * width, v_top, width, v_bottom - v_top])

    def _placement(self, robot_pose: PlanarPose, position: np.ndarray, index: int):
        """(tlwh of the body clipped to the image, depth) or None when not in view."""
        geometry = self._geometry(robot_pose, position)
        if geometry is None:
            return None
        x, y, w, h = self._extent(*geometry[:3], self.sprite_of(index))
        k = self.intrinsics
        clipped = np.array([max(x, 0.0), max(y, 0.0), min(x + w, k.width), min(y + h, k.height)])
        if clipped[2] <= clipped[0] or clipped[3] <= clipped[1]:
            return None
        return np.array([clipped[0], clipped[1], clipped[2] - clipped[0], clipped[3] - clipped[1]]), geometry[3]

    def render(self, robot_pose: PlanarPose | tuple[float, float, float], human_pos: np.ndarray,
               human_radius) -> tuple[np.ndarray, np.ndarray]:
        """Colour and aligned depth of the scene.

        Parameters
        ----------
        robot_pose : the robot base's pose in the navigation frame, a :class:`PlanarPose` or
            (x m, y m, yaw rad).
        human_pos : (N, 2) human positions (m) in the navigation frame.
        human_radius : (N,) or scalar body radii (m).

        Returns
        -------
        rgb : (H, W, 3) uint8.
        depth : (H, W) uint16 millimetres, 0 where nothing is within ``far``.
        """
        robot_pose = _as_pose(robot_pose)
        image = self._background.copy()
        zbuffer = self._floor_depth.copy()
        positions = np.asarray(human_pos, dtype=np.float64).reshape(-1, 2)
        radii = np.broadcast_to(np.asarray(human_radius, dtype=np.float64), (len(positions),))
        for view in self.views(robot_pose, positions):
            self._draw(image, zbuffer, robot_pose, positions[view.index], float(radii[view.index]), view.index)
        depth = np.where(zbuffer <= self.far, np.round(zbuffer * 1000.0), 0.0)
        return image, np.clip(depth, 0, 65535).astype(np.uint16)

    def _draw(self, image: np.ndarray, zbuffer: np.ndarray, robot_pose: PlanarPose, position: np.ndarray,
              radius: float, index: int) -> None:
        k, sprite = self.intrinsics, self.sprite_of(index)
        u_axis, v_top, v_bottom, axis_depth = self._geometry(robot_pose, position)
        x, y, w, h = self._extent(u_axis, v_top, v_bottom, sprite)
        c0, r0 = max(0, int(np.floor(x))), max(0, int(np.floor(y)))
        c1, r1 = min(k.width, int(np.ceil(x + w))), min(k.height, int(np.ceil(y + h)))
        if c1 <= c0 or r1 <= r0:
            return
        pixels_per_metre = h / HUMAN_HEIGHT
        # Work in the body's rectangle only: grey level + 1 where drawn (0 elsewhere), and which
        # drawn pixels are the dark clothes (recoloured).
        layer = np.zeros((r1 - r0, c1 - c0), np.float32)
        coat = np.zeros(layer.shape, bool)
        self._paste(sprite, layer, coat, x - c0, y - r0,
                    (HUMAN_HEIGHT - sprite.bottom) * pixels_per_metre / sprite.gray.shape[0])
        # Below the photo (which ends at the thighs): two dark trouser legs.
        leg_width, gap = 0.13 * pixels_per_metre, 0.06 * pixels_per_metre
        leg_top = v_top + (HUMAN_HEIGHT - sprite.bottom - 0.05) * pixels_per_metre - r0
        for side in (-1.0, 1.0):
            left = x + sprite.legs * w + side * 0.5 * (gap + leg_width) - 0.5 * leg_width - c0
            rows = slice(int(max(0, np.floor(leg_top))), int(min(layer.shape[0], np.ceil(v_bottom - r0))))
            cols = slice(int(max(0, np.floor(left))), int(min(layer.shape[1], np.ceil(left + leg_width))))
            fresh = layer[rows, cols] == 0
            layer[rows, cols][fresh] = 45.0 + 1.0
            coat[rows, cols][fresh] = True
        # Depth: the front of an upright cylinder of the human's radius around the body axis.
        lateral = (np.arange(c0, c1) + 0.5 - u_axis) * axis_depth / k.fx
        front = np.where(np.abs(lateral) < radius,
                         axis_depth - np.sqrt(np.clip(radius * radius - lateral * lateral, 0.0, None)), axis_depth)
        region = (slice(r0, r1), slice(c0, c1))
        depth = np.broadcast_to(front.astype(np.float32), layer.shape)
        visible = (layer > 0) & (depth < zbuffer[region])
        zbuffer[region][visible] = depth[visible]
        gray = layer[visible] - 1.0
        pixels = np.repeat(gray[:, None], 3, axis=1)
        is_coat = coat[visible]
        # Dark clothes take the human's colour, shaded by the photo's brightness.
        colour = self.colors[index % len(self.colors)].astype(np.float32)
        pixels[is_coat] = colour * (0.35 + gray[is_coat, None] / 110.0)
        image[region][visible] = np.clip(pixels, 0, 255).astype(np.uint8)

    @staticmethod
    def _paste(sprite: PersonSprite, layer: np.ndarray, coat: np.ndarray, x0: float, y0: float,
               scale: float) -> None:
        """Resample ``sprite`` at ``scale`` with its top-left corner at (x0, y0) of ``layer``."""
        rows, cols = layer.shape
        # Pixel centres of the layer mapped back into the sprite; only the layer's part is
        # resampled (a near human's photo is larger than the image).
        map_x = ((np.arange(cols) + 0.5 - x0) / scale - 0.5).astype(np.float32)
        map_y = ((np.arange(rows) + 0.5 - y0) / scale - 0.5).astype(np.float32)
        inside = (((map_y >= -0.5) & (map_y <= sprite.gray.shape[0] - 0.5))[:, None]
                  & ((map_x >= -0.5) & (map_x <= sprite.gray.shape[1] - 0.5))[None, :])
        if not inside.any():
            return
        mx, my = np.meshgrid(map_x, map_y)
        gray = cv2.remap(sprite.gray, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        layer[inside] = gray[inside].astype(np.float32) + 1.0
        coat[inside] = cv2.remap(sprite.coat.astype(np.uint8), mx, my, cv2.INTER_NEAREST)[inside] > 0
