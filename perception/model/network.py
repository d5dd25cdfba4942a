"""GraspRCNN: the paper's two-stage multi-grasp detector from torchvision detection parts.

Stage 1, the grasp proposal network: torchvision's ``RegionProposalNetwork`` with an ``RPNHead`` and
an ``AnchorGenerator`` of 3 scales x 3 aspect ratios on the shared stride-16 map, trained on the
axis-aligned "reset" boxes of the ground-truth grasps (``Grasp.reset_box()``).

Stage 2: ``MultiScaleRoIAlign`` from the same map -> box head -> ``FastRCNNPredictor`` with R + 1
classes (class 0 = no grasp, the detection background, competing with the R angle classes) and
per-class box regression, inside :class:`GraspRoIHeads`, a thin ``RoIHeads`` subclass whose decoding
follows the paper: each proposal takes its best class; if that is the null class the proposal is
rejected; survivors go through per-class NMS (classes 1 and R are one orientation and share an NMS
group).

Input: uint8 (B, C, H, W) tensors built by perception/preprocess.py; the network normalises.
"""

from __future__ import annotations

from collections import OrderedDict

import torch
import torch.nn.functional as F
from torch import nn
from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.faster_rcnn import FastRCNNPredictor
from torchvision.models.detection.image_list import ImageList
from torchvision.models.detection.roi_heads import RoIHeads
from torchvision.models.detection.rpn import (
    RegionProposalNetwork,
    RPNHead,
    concat_box_prediction_layers,
)
from torchvision.ops import MultiScaleRoIAlign
from torchvision.ops import boxes as box_ops

from perception.config import DetectorConfig
from perception.model.backbone import build_backbone


class GraspRoIHeads(RoIHeads):
    """RoIHeads whose decoding rejects a proposal by the null class (``null_rule``), with an
    optional fallback to the ``null_fallback`` least-null proposals of an image where the rule
    rejects them all (perception/config.py)."""

    def __init__(self, *args, num_angle_classes: int = 19, null_rule: str = "best",
                 null_fallback: int = 0, **kwargs):
        super().__init__(*args, **kwargs)
        self.num_angle_classes = num_angle_classes
        self.null_rule = null_rule
        self.null_fallback = null_fallback

    def postprocess_detections(self, class_logits, box_regression, proposals, image_shapes):
        boxes_per_image = [p.shape[0] for p in proposals]
        pred_boxes = self.box_coder.decode(box_regression, proposals)  # (N, K, 4)
        pred_scores = F.softmax(class_logits, -1)
        all_boxes, all_scores, all_labels = [], [], []
        for boxes, scores, shape in zip(pred_boxes.split(boxes_per_image, 0),
                                        pred_scores.split(boxes_per_image, 0), image_shapes):
            limit = self.detections_per_img
            if self.null_rule == "total":
                best, best_score = _least_null(scores)
                keep = (scores[:, 0] < 0.5) & (best_score > self.score_thresh)
            else:
                best_score, best = scores.max(dim=1)
                keep = (best != 0) & (best_score > self.score_thresh)
            if self.null_fallback and not bool(keep.any()):
                best, best_score = _least_null(scores)
                keep = best_score > self.score_thresh
                limit = min(limit, self.null_fallback)
            idx = torch.where(keep)[0]
            labels = best[idx]
            sc = best_score[idx]
            bx = boxes[idx, labels]
            bx = box_ops.clip_boxes_to_image(bx, shape)
            k = box_ops.remove_small_boxes(bx, min_size=1.0)
            bx, sc, labels = bx[k], sc[k], labels[k]
            group = torch.where(labels == self.num_angle_classes, torch.ones_like(labels), labels)
            k = box_ops.batched_nms(bx, sc, group, self.nms_thresh)[:limit]
            all_boxes.append(bx[k])
            all_scores.append(sc[k])
            all_labels.append(labels[k])
        return all_boxes, all_scores, all_labels


def _least_null(scores: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per proposal: the best angle class (1..R) and the score 1 - p(null)."""
    _, best = scores[:, 1:].max(dim=1)
    return best + 1, 1.0 - scores[:, 0]


class MLPBoxHead(nn.Module):
    """Flattened ROI (already channel-reduced) -> 2 fully connected layers."""

    def __init__(self, in_features: int, hidden: int):
        super().__init__()
        self.fc6 = nn.Linear(in_features, hidden)
        self.fc7 = nn.Linear(hidden, hidden)

    def forward(self, x):
        x = x.flatten(1)
        return F.relu(self.fc7(F.relu(self.fc6(x))))


class C4BoxHead(nn.Module):
    """ResNet block 4 on the ROI, then global average pooling (the paper's head)."""

    def __init__(self, layer4: nn.Module):
        super().__init__()
        self.layer4 = layer4

    def forward(self, x):
        return self.layer4(x).mean(dim=(2, 3))


class GraspRCNN(nn.Module):
    def __init__(self, cfg: DetectorConfig, pretrained: bool = False):
        super().__init__()
        self.cfg = cfg
        n = cfg.in_channels
        self.register_buffer("pixel_mean", torch.tensor(cfg.pixel_mean[:n]).view(1, n, 1, 1) * 255.0)
        self.register_buffer("pixel_std", torch.tensor(cfg.pixel_std[:n]).view(1, n, 1, 1) * 255.0)
        self.backbone, channels, layer4, head_channels = build_backbone(cfg, pretrained)

        anchors = AnchorGenerator(sizes=(tuple(cfg.anchor_sizes),), aspect_ratios=(tuple(cfg.aspect_ratios),))
        self.rpn = RegionProposalNetwork(
            anchors, RPNHead(channels, anchors.num_anchors_per_location()[0]),
            fg_iou_thresh=cfg.rpn_fg_iou_thresh, bg_iou_thresh=cfg.rpn_bg_iou_thresh,
            batch_size_per_image=cfg.rpn_batch_size_per_image,
            positive_fraction=cfg.rpn_positive_fraction,
            pre_nms_top_n=dict(training=cfg.rpn_pre_nms_top_n_train, testing=cfg.rpn_pre_nms_top_n_test),
            post_nms_top_n=dict(training=cfg.rpn_post_nms_top_n_train, testing=cfg.rpn_post_nms_top_n_test),
            nms_thresh=cfg.rpn_nms_thresh)

        s = cfg.roi_output_size
        if cfg.head == "c4":
            if layer4 is None:
                raise ValueError("head 'c4' needs the resnet50_c4 backbone")
            self.roi_reduce = None
            pool = MultiScaleRoIAlign(["0"], s, cfg.roi_sampling_ratio)
            box_head = C4BoxHead(layer4)
            rep = head_channels
        elif cfg.head == "mlp":
            # the channel reduction is applied to the whole map once (cheaper than per ROI)
            r = cfg.head_reduce_channels
            self.roi_reduce = nn.Sequential(nn.Conv2d(channels, r, 1), nn.ReLU(inplace=True))
            pool = MultiScaleRoIAlign(["roi"], s, cfg.roi_sampling_ratio)
            box_head = MLPBoxHead(r * s * s, cfg.head_hidden)
            rep = cfg.head_hidden
        else:
            raise ValueError(f"unknown head {cfg.head!r}")
        self.roi_heads = GraspRoIHeads(
            pool, box_head, FastRCNNPredictor(rep, cfg.num_classes),
            fg_iou_thresh=cfg.box_fg_iou_thresh, bg_iou_thresh=cfg.box_bg_iou_thresh,
            batch_size_per_image=cfg.box_batch_size_per_image,
            positive_fraction=cfg.box_positive_fraction, bbox_reg_weights=None,
            score_thresh=cfg.box_score_thresh, nms_thresh=cfg.box_nms_thresh,
            detections_per_img=cfg.detections_per_img, num_angle_classes=cfg.num_angle_classes,
            null_rule=cfg.null_rule, null_fallback=cfg.null_fallback)

    def forward(self, images: torch.Tensor, targets: list[dict] | None = None):
        """images: uint8/float (B, C, H, W) 0..255. Training: dict of losses; eval: list of dicts
        with ``boxes`` (reset boxes x1 y1 x2 y2, input pixels), ``labels`` (1..R), ``scores``."""
        if images.dim() != 4 or images.shape[1] != self.cfg.in_channels:
            raise ValueError(f"expected (B, {self.cfg.in_channels}, H, W) input, got {tuple(images.shape)}")
        if self.training and targets is None:
            raise ValueError("targets are needed in training mode")
        x = (images.float() - self.pixel_mean) / self.pixel_std
        feat = self.backbone(x)
        h, w = x.shape[-2:]
        image_list = ImageList(x, [(h, w)] * x.shape[0])
        proposals, rpn_losses = self.rpn(image_list, OrderedDict([("0", feat)]), targets)
        features = OrderedDict([("0", feat)])
        if self.roi_reduce is not None:
            features["roi"] = self.roi_reduce(feat)
        detections, det_losses = self.roi_heads(features, proposals, image_list.image_sizes, targets)
        if self.training:
            return {**rpn_losses, **det_losses}
        return detections

    # ---- inference in stages (eval mode; the same arithmetic as forward) ------------------------
    # dense -> propose -> pool -> head -> decode. ``dense`` (normalisation, backbone, the RPN head's
    # convolutions, the ROI channel reduction) and ``head`` (box head + predictor on pooled ROIs) are
    # fixed-shape tensor programs: the ONNX backend (perception/onnx_backend.py) exports exactly
    # these two and shares the data-dependent rest (anchors, top-k, NMS, RoIAlign, decoding).
    def dense(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """uint8/float (B, C, H, W) -> RPN objectness (B, A, h, w), RPN deltas (B, 4A, h, w) and the
        map the ROIs are pooled from (B, r, h, w)."""
        x = (images.float() - self.pixel_mean) / self.pixel_std
        feat = self.backbone(x)
        logits, deltas = self.rpn.head([feat])
        roi = self.roi_reduce(feat) if self.roi_reduce is not None else feat
        return logits[0], deltas[0], roi

    def propose(self, objectness: torch.Tensor, deltas: torch.Tensor,
                image_size: tuple[int, int]) -> list[torch.Tensor]:
        """RPN outputs -> proposals per image (RegionProposalNetwork.forward, eval mode)."""
        b = objectness.shape[0]
        h, w = image_size
        image_list = ImageList(objectness.new_empty((b, 0, h, w)), [(h, w)] * b)
        anchors = self.rpn.anchor_generator(image_list, [objectness])
        n_per_level = [objectness[0].numel()]
        obj, pred = concat_box_prediction_layers([objectness], [deltas])
        proposals = self.rpn.box_coder.decode(pred.detach(), anchors).view(b, -1, 4)
        boxes, _ = self.rpn.filter_proposals(proposals, obj, image_list.image_sizes, n_per_level)
        return boxes

    def pool(self, roi_map: torch.Tensor, proposals: list[torch.Tensor],
             image_size: tuple[int, int]) -> torch.Tensor:
        """RoIAlign of every proposal -> (sum N, r, s, s)."""
        pool = self.roi_heads.box_roi_pool
        return pool(OrderedDict([(pool.featmap_names[0], roi_map)]), proposals, [image_size] * len(proposals))

    def head(self, pooled: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Pooled ROIs -> class logits (N, R + 1), per-class box deltas (N, 4 (R + 1))."""
        return self.roi_heads.box_predictor(self.roi_heads.box_head(pooled))

    def decode(self, class_logits: torch.Tensor, box_regression: torch.Tensor,
               proposals: list[torch.Tensor], image_size: tuple[int, int]) -> list[dict]:
        """Null-class rule, per-class NMS -> one dict (boxes, labels, scores) per image."""
        boxes, scores, labels = self.roi_heads.postprocess_detections(
            class_logits, box_regression, proposals, [image_size] * len(proposals))
        return [{"boxes": b, "labels": lab, "scores": s} for b, s, lab in zip(boxes, scores, labels)]


def build_model(cfg: DetectorConfig, pretrained: bool = False) -> GraspRCNN:
    """The network of ``cfg``; ``pretrained``: its backbone from the ImageNet weights the config names
    (for a new training run)."""
    return GraspRCNN(cfg, pretrained)
