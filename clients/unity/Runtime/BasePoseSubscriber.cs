// Places a GameObject at the calibrated Touch base pose (base_pose) in the space the poses are
// published in: put the target under the XR Origin's Camera Offset, or under the world anchor when
// HeadAndIndexTipPublisher publishes relative to one; its local axes are then the Touch's
// OpenHaptics axes with z mirrored (FrameContract.DevicePointInWorld places a device point in mm).
// A stale pose (the daemon's calibration was made in another world_id) is not applied.
using System;
using UnityEngine;

namespace HapticAlign
{
    [Serializable] public class BasePose
    {
        public float[] position; public float[] orientation; public float[] position_std_m;
        public string method; public int n_presses; public bool final; public string session_id; public string convention;
        public bool restored; public bool stale; public float age_s; public string world_id; public int refined_by_checks;
    }
    [Serializable] class BasePoseFrame { public string op; public string key; public BasePose payload; }

    [RequireComponent(typeof(HapticAlignConnection))]
    public class BasePoseSubscriber : MonoBehaviour
    {
        [Tooltip("moved to the Touch's base; a child of the XR Origin's Camera Offset (or of the world anchor)")] public Transform target;
        [Tooltip("only the final pose of a session (else every estimate from the 6th press on)")] public bool finalOnly = true;
        public BasePose Last { get; private set; }

        void Awake()
        {
            var connection = GetComponent<HapticAlignConnection>();
            connection.Subscribe("base_pose");
            connection.Sample += OnSample;
        }

        void OnSample(string key, string frame)
        {
            if (key != "base_pose") return;
            var b = JsonUtility.FromJson<BasePoseFrame>(frame).payload;
            if (finalOnly && !b.final) return;
            if (b.stale)
            {
                Debug.LogWarning("hapticalign: the calibration was made in world " + b.world_id + ", not this one: recalibrate, or restore the anchor");
                Last = b;
                return;
            }
            var p = new Vector3(b.position[0], b.position[1], b.position[2]);
            var q = new Quaternion(b.orientation[0], b.orientation[1], b.orientation[2], b.orientation[3]);
            if (b.convention == "openxr") { p = FrameContract.MirrorPosition(p); q = FrameContract.MirrorRotation(q); }
            target.localPosition = p;
            target.localRotation = q;
            Last = b;
        }
    }
}
