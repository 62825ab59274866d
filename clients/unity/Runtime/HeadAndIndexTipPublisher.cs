// Publishes the head pose (xr/hmd) and the index-tip joint (xr/fingertip, XR Hands) each frame.
// Poses are taken in the tracking space (the XR Origin's Camera Offset: the camera's local pose,
// and XR Hands' joint poses), in Unity's axes; they are mirrored to OpenXR's when the daemon
// speaks openxr (the hello says which), so either xr.world_convention works.
//
// Every HMD sample carries world_id (docs/clients.md, "The headset's world"): with a located spatial
// anchor (worldAnchor set, anchorId its persistent id) the poses are published relative to the
// anchor and world_id is anchorId, so a calibration stays valid across launches that find the
// anchor again; without one, world_id is this launch's XR session id (a new GUID each launch), so
// the daemon marks a calibration from another launch stale instead of using it in a moved origin.
using System.Collections.Generic;
using System.Diagnostics;
using UnityEngine;
using UnityEngine.XR.Hands;

namespace HapticAlign
{
    [RequireComponent(typeof(HapticAlignConnection))]
    public class HeadAndIndexTipPublisher : MonoBehaviour
    {
        [Tooltip("the XR camera (a child of the XR Origin's Camera Offset)")] public Transform head;
        [Tooltip("the hand whose index fingertip rests on the stylus button")] public Handedness hand = Handedness.Right;
        [Tooltip("the located spatial anchor near the Touch (e.g. an ARAnchor's or OVRSpatialAnchor's transform); set it once the anchor is located, leave it empty while it is not")]
        public Transform worldAnchor;
        [Tooltip("the anchor's persistent id (a UUID) that the app saves and loads: sent as world_id while worldAnchor is set")]
        public string anchorId = "";

        HapticAlignConnection connection;
        XRHandSubsystem hands;
        long seqHmd, seqTip;
        string sessionId;

        /// <summary>What this app sends as world_id now (Wire.WorldId).</summary>
        public string WorldId { get { return Wire.WorldId(anchorId, worldAnchor != null, sessionId); } }

        void Awake()
        {
            connection = GetComponent<HapticAlignConnection>();
            if (head == null && Camera.main != null) head = Camera.main.transform;
            sessionId = Wire.NewSessionId();
        }

        /// <summary>A tracking-space pose as published: relative to the anchor while one is located.</summary>
        void InWorld(ref Vector3 p, ref Quaternion q)
        {
            if (worldAnchor == null || head.parent == null) return;
            Transform space = head.parent;   // the XR Origin's Camera Offset: the tracking space
            Vector3 wp = space.TransformPoint(p);
            Quaternion wq = space.rotation * q;
            FrameContract.RelativeTo(worldAnchor.position, worldAnchor.rotation, wp, wq, out p, out q);
        }

        /// <summary>This app's clock in int64 ns (the daemon learns the offset to its own).</summary>
        static long NowNs()
        {
            long ticks = Stopwatch.GetTimestamp(), f = Stopwatch.Frequency;
            return ticks / f * 1000000000L + ticks % f * 1000000000L / f;
        }

        void Update()
        {
            var client = connection.Client;
            if (client == null || !client.IsOpen || connection.Convention == null) return;
            bool openxr = connection.Convention == "openxr";
            long t = NowNs();
            Vector3 p = head.localPosition;
            Quaternion q = head.localRotation;
            InWorld(ref p, ref q);
            if (openxr) { p = FrameContract.MirrorPosition(p); q = FrameContract.MirrorRotation(q); }
            client.TrySend(Wire.Put("xr/hmd", Wire.Hmd(t, p, q, seqHmd++, WorldId)));

            if (hands == null || !hands.running)
            {
                var found = new List<XRHandSubsystem>();
                SubsystemManager.GetSubsystems(found);
                hands = found.Count > 0 ? found[0] : null;
            }
            Pose tip = default(Pose);
            bool tracked = false;
            if (hands != null)
            {
                XRHand h = hand == Handedness.Left ? hands.leftHand : hands.rightHand;
                tracked = h.isTracked && h.GetJoint(XRHandJointID.IndexTip).TryGetPose(out tip);
            }
            if (tracked)
            {
                p = tip.position; q = tip.rotation;
                InWorld(ref p, ref q);
                if (openxr) { p = FrameContract.MirrorPosition(p); q = FrameContract.MirrorRotation(q); }
            }
            client.TrySend(Wire.Put("xr/fingertip", Wire.Fingertip(t, tracked, p, q, seqTip++)));
        }
    }
}
