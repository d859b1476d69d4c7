using System;
using System.Collections.Generic;
using Bcssn.Sim.Frames;
using Bcssn.Sim.Geometry;
using Bcssn.Sim.Protocol;
using Bcssn.Sim.Session;

namespace Bcssn.Sim.ReferenceClient
{
    /// <summary>
    /// A kinematic Unity vehicle in the reference scene, stepping as BcssnVehicleAgent does with actuation = Kinematic
    /// (the C# twin of bridge/unity_client.py UnityReferenceClient): observe in Unity's frame, convert with the package
    /// (UnityScene), step the session, follow trajectory_world for one dt (TrajectoryFollower) and move there as
    /// Rigidbody.MovePosition/MoveRotation would, velocities from the displacement. A box overlap with a road user is
    /// this world's collision (Unity's OnCollisionEnter), counted once per road user and episode.
    /// </summary>
    public sealed class ReferenceWorld
    {
        private const double LengthM = 4.5, WidthM = 1.9, AgentLengthM = 4.5, AgentWidthM = 1.9;
        private readonly BcssnSession session;
        private readonly ReferenceScene scene;
        private readonly double dtS;
        private readonly HashSet<long> collided = new HashSet<long>();

        /// <summary>Starts episode <paramref name="episodeId"/> of <paramref name="scene"/> on <paramref name="session"/>.</summary>
        public ReferenceWorld(BcssnSession session, ReferenceScene scene, long episodeId, double dtS)
        {
            this.session = session;
            this.scene = scene;
            this.dtS = dtS;
            EpisodeId = episodeId;
            Ego = scene.StartEgo();
            Collisions = new Dictionary<CollisionType, long>();
        }

        /// <summary>The episode's id.</summary>
        public long EpisodeId { get; private set; }

        /// <summary>The ego, Unity frame.</summary>
        public UnityBody Ego { get; private set; }

        /// <summary>Observations sent so far.</summary>
        public long Steps { get; private set; }

        /// <summary>Distance driven, m.</summary>
        public double DistanceM { get; private set; }

        /// <summary>Collisions by type so far.</summary>
        public Dictionary<CollisionType, long> Collisions { get; private set; }

        /// <summary>One step: observe, get the action (or the session's brake fallback), move the ego for dt.</summary>
        public StepResult Step()
        {
            var observation = new Observation
            {
                WorldId = session.WorldId, EpisodeId = EpisodeId, Step = Steps, SimTimeS = Steps * dtS,
                Ego = UnityScene.Ego(Ego, LengthM, WidthM, 0.0),
            };
            foreach (KeyValuePair<long, UnityBody> agent in scene.AgentsAt(Steps, dtS))
                observation.Agents.Add(UnityScene.Agent(agent.Value, agent.Key, AgentLengthM, AgentWidthM, AgentLabel.Car));
            StepResult result = session.Step(observation);
            var start = new Waypoint { XM = observation.Ego.XM, YM = observation.Ego.YM, YawRad = observation.Ego.YawRad };
            MoveTo(new TrajectoryFollower(start, result.Action).PoseAt(dtS));
            Steps++;
            CountCollisions(observation.Agents);
            return result;
        }

        /// <summary>The episode's lane map.</summary>
        public MapMessage EpisodeMap() { return scene.Map(session.WorldId, EpisodeId); }

        /// <summary>The episode's summary for the server's metrics.</summary>
        public EpisodeEnd Summary()
        {
            return new EpisodeEnd
            {
                WorldId = session.WorldId, EpisodeId = EpisodeId, Scenario = "unity-reference", Seed = scene.Seed,
                Steps = Steps, Miles = DistanceM / 1609.344, Collisions = new Dictionary<CollisionType, long>(Collisions),
            };
        }

        private void MoveTo(Waypoint pose)
        {
            UnityPose target = FrameConversion.WaypointToUnity(pose, Ego.Position.Y);
            double unityYaw = FrameConversion.YawToUnity(pose.YawRad);
            double turn = unityYaw - FrameConversion.UnityYawOf(Ego.Rotation);
            Vec3 displacement = new Vec3(target.Position.X - Ego.Position.X, target.Position.Y - Ego.Position.Y, target.Position.Z - Ego.Position.Z);
            DistanceM += displacement.Length;
            Ego = new UnityBody
            {
                Position = target.Position,
                Rotation = target.Rotation,
                Velocity = new Vec3(displacement.X / dtS, displacement.Y / dtS, displacement.Z / dtS),
                AngularVelocity = new Vec3(0.0, Math.Atan2(Math.Sin(turn), Math.Cos(turn)) / dtS, 0.0),
            };
        }

        /// <summary>Overlap of the ego's box (after the move) with each road user's box (as observed), planner frame.</summary>
        private void CountCollisions(List<AgentBox> agents)
        {
            EgoState ego = UnityScene.Ego(Ego, LengthM, WidthM, 0.0);
            foreach (AgentBox agent in agents)
            {
                if (collided.Contains(agent.TrackId) || !Overlap(ego.XM, ego.YM, ego.YawRad, LengthM, WidthM, agent)) continue;
                collided.Add(agent.TrackId);
                double dx = agent.XM - ego.XM, dy = agent.YM - ego.YM, cos = Math.Cos(ego.YawRad), sin = Math.Sin(ego.YawRad);
                CollisionType type = CollisionClassifier.Classify(cos * dx + sin * dy, -sin * dx + cos * dy, LengthM, WidthM);
                long count;
                Collisions.TryGetValue(type, out count);
                Collisions[type] = count + 1;
            }
        }

        /// <summary>Separating-axis test of two oriented rectangles.</summary>
        private static bool Overlap(double x, double y, double yaw, double length, double width, AgentBox other)
        {
            double[] axes = { yaw, yaw + Math.PI / 2, other.YawRad, other.YawRad + Math.PI / 2 };
            foreach (double axis in axes)
            {
                double ux = Math.Cos(axis), uy = Math.Sin(axis);
                double distance = Math.Abs((other.XM - x) * ux + (other.YM - y) * uy);
                if (distance > HalfProjection(yaw, length, width, ux, uy) + HalfProjection(other.YawRad, other.LengthM, other.WidthM, ux, uy))
                    return false;
            }
            return true;
        }

        private static double HalfProjection(double yaw, double length, double width, double ux, double uy)
        {
            double cos = Math.Cos(yaw), sin = Math.Sin(yaw);
            return 0.5 * length * Math.Abs(cos * ux + sin * uy) + 0.5 * width * Math.Abs(-sin * ux + cos * uy);
        }
    }
}
