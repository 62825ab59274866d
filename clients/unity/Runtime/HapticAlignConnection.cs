// One connection to the station's gateway, shared by the publisher and the subscriber. Reads the
// gateway's hello (station, world convention) and hands each sample to whoever listens on its key.
using System;
using System.Collections.Generic;
using UnityEngine;

namespace HapticAlign
{
    [Serializable] class FrameHead { public string op; public string key; public string convention; public string reason; public string message; }

    public class HapticAlignConnection : MonoBehaviour
    {
        [Tooltip("ws://<station host>:8780/ (hapticalign gateway ws)")] public string url = "ws://127.0.0.1:8780/";
        [Tooltip("the station's token (gateway.token_file); required when the gateway listens beyond loopback")] public string token = "";

        /// <summary>The daemon's xr.world_convention from the hello: "unity" or "openxr".</summary>
        public string Convention { get; private set; }
        public GatewayClient Client { get; private set; }
        public event Action<string, string> Sample;      // key, the whole frame's JSON
        readonly List<string> subscriptions = new List<string>();

        async void Start()
        {
            Client = new GatewayClient();
            try
            {
                await Client.ConnectAsync(new Uri(url), token);
                if (subscriptions.Count > 0) Client.TrySend(Wire.Sub(subscriptions.ToArray()));
            }
            catch (Exception e)
            {
                Debug.LogError("hapticalign: cannot connect to " + url + ": " + e.Message);
            }
        }

        public void Subscribe(string key)
        {
            subscriptions.Add(key);
            if (Client != null && Client.IsOpen) Client.TrySend(Wire.Sub(key));
        }

        void Update()
        {
            if (Client == null) return;
            string frame;
            while (Client.TryReceive(out frame))
            {
                var head = JsonUtility.FromJson<FrameHead>(frame);
                if (head.op == "hello") Convention = head.convention;
                else if (head.op == "sample" && Sample != null) Sample(head.key, frame);
                else if (head.op == "error") Debug.LogWarning("hapticalign gateway: " + head.reason + ": " + head.message);
            }
        }

        void OnDestroy()
        {
            if (Client != null) Client.Dispose();
        }
    }
}
