// Publishes the head pose (xr/hmd) and the index-tip joint (xr/fingertip, XR Hands) each frame.
// Poses are taken in the tracking space (the XR Origin's Camera Offset: the camera's local pose,
// and XR Hands' joint poses), in Unity's axes; they are mirrored to OpenXR's when the daemon
// speaks openxr (the hello says which), so either xr.world_convention works.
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

        HapticAlignConnection connection;
        XRHandSubsystem hands;
        long seqHmd, seqTip;

        void Awake()
        {
            connection = GetComponent<HapticAlignConnection>();
            if (head == null && Camera.main != null) head = Camera.main.transform;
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
            if (openxr) { p = FrameContract.MirrorPosition(p); q = FrameContract.MirrorRotation(q); }
            client.TrySend(Wire.Put("xr/hmd", Wire.Hmd(t, p, q, seqHmd++)));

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
                if (openxr) { p = FrameContract.MirrorPosition(p); q = FrameContract.MirrorRotation(q); }
            }
            client.TrySend(Wire.Put("xr/fingertip", Wire.Fingertip(t, tracked, p, q, seqTip++)));
        }
    }
}
